"""Faults and hostile input: every case ends as one clear error line and a non-zero exit
(or a recovery), never a traceback, a second writer, or a partial set of outputs; what
was already finished (tiles, older outputs) is kept."""

import errno
import json
import os
import threading
from pathlib import Path

import numpy as np
import pytest

from dpwarp import output, pyramid, tilestore
from dpwarp.cli.atlas import entry as atlas
from dpwarp.cli.flipmap import entry as flipmap
from dpwarp.tilestore import StoreError, TileStore

# 9 tiles (every pixel integrated: the counts below are the full grid's)
SMALL = ["--res", "24", "--tile", "8", "--t-max", "3", "--dt", "0.05", "--device", "cpu", "--no-symmetry", "--quiet"]
OUTS = (".npy", ".png", ".json")
KEY = {"map": "test", "params": {"res": 24}}


def run(capsys, *args, cmd=flipmap):
    """``(exit code, stderr lines)`` of one in-process command run."""
    capsys.readouterr()
    rc = cmd(list(args))
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err, err
    return rc, err.splitlines()


def one_error(capsys, *args, code=None, cmd=flipmap, has=""):
    rc, lines = run(capsys, *args, cmd=cmd)
    assert rc != 0 and (code is None or rc == code), (rc, lines)
    assert len(lines) == 1 and "error" in lines[0] and has in lines[0], lines
    return lines[0]


def outputs(prefix):
    return {s: Path(str(prefix) + s).read_bytes() for s in OUTS}


def tile_files(prefix):
    return sorted((Path(str(prefix) + ".tiles") / "tiles").glob("*.tile"))


def temporaries(folder):
    return [p for p in Path(folder).rglob("*.tmp")]


@pytest.fixture(scope="module")
def done(tmp_path_factory):
    """A finished small run: its folder, prefix and outputs."""
    d = tmp_path_factory.mktemp("done")
    assert flipmap([*SMALL, "--out", str(d / "m")]) == 0
    return d / "m", outputs(d / "m")


def copy_run(done, tmp_path):
    import shutil

    prefix, _ = done
    for p in prefix.parent.iterdir():
        (shutil.copytree if p.is_dir() else shutil.copy2)(p, tmp_path / p.name)
    return tmp_path / prefix.name


# the lock ----------------------------------------------------------------------------


def test_deleting_or_replacing_the_lock_file_admits_no_second_writer(tmp_path):
    folder = tmp_path / "m.tiles"
    with TileStore.open(folder, KEY, 24, 8):
        for name in ("lock",):  # what a user might delete or replace while the run goes on
            (folder / name).unlink(missing_ok=True)
            (folder / name).write_text("x")
        with pytest.raises(StoreError, match="in use"):
            TileStore.open(folder, KEY, 24, 8)


def test_a_replaced_work_folder_stops_the_old_writer(tmp_path):
    folder = tmp_path / "m.tiles"
    a = TileStore.open(folder, KEY, 24, 8)
    try:
        t = a.tiles[0]
        a.save(t, np.zeros((t.rows, t.cols)), np.zeros((t.rows, t.cols), np.int32), 1)
        folder.rename(tmp_path / "moved.tiles")
        with TileStore.open(folder, KEY, 24, 8) as b:  # a new folder under the same name is free
            with pytest.raises(StoreError, match="deleted or replaced"):
                a.save(t, np.zeros((t.rows, t.cols)), np.zeros((t.rows, t.cols), np.int32), 1)
            assert b.n_done == 0 and not list((folder / "tiles").iterdir())
    finally:
        a.close()


# output paths ------------------------------------------------------------------------


@pytest.mark.parametrize("blocker", [".png", ".npy", ".json", ".tiles", "_files"])
def test_a_folder_in_the_way_is_refused_before_any_work(tmp_path, capsys, blocker):
    blocked = tmp_path / ("p" + blocker)
    if blocker == ".tiles":
        blocked.write_text("not a folder")
    else:
        blocked.mkdir()
    extra = ["--pyramid", "on"] if blocker == "_files" else []
    if blocker == "_files":
        blocked.rmdir()
        blocked.write_text("a file where the pyramid folder goes")
    one_error(capsys, *SMALL, *extra, "--out", str(tmp_path / "p"), code=2, has="--out")
    assert sorted(p.name for p in tmp_path.iterdir()) == [blocked.name]


def test_status_npy_in_the_way_of_a_sensitivity_map(tmp_path, capsys):
    (tmp_path / "p.status.npy").mkdir()
    one_error(capsys, *SMALL, "--map", "energy", "--out", str(tmp_path / "p"), code=2, has="p.status.npy")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.status.npy"]


def test_atlas_png_in_the_way_is_refused_before_any_work(tmp_path, capsys, saved_atlas):
    (tmp_path / "a.png").mkdir()
    base = ["--res", "8", "--t-max", "2", "--dt", "0.05", "--device", "cpu", "--quiet", "--sweep", "m2/m1=1,2"]
    one_error(capsys, *base, "--out", str(tmp_path / "a"), cmd=atlas, code=2, has="a.png")
    one_error(capsys, "--from-data", str(saved_atlas), "--out", str(tmp_path / "a"), cmd=atlas, code=2, has="a.png")
    assert [p.name for p in tmp_path.iterdir()] == ["a.png"]


def test_assembly_is_all_or_nothing_when_a_rename_fails(tmp_path, capsys, done, monkeypatch):
    prefix = copy_run(done, tmp_path)
    old = outputs(prefix)
    real, failed = os.replace, []

    def failing(src, dst, *a, **kw):  # the new PNG's rename fails once (after the .npy's succeeded)
        if str(dst).endswith(".png") and f".dpw-{output.temp_tag(prefix)}-{os.getpid()}-" in str(src) \
                and not str(src).endswith(".old.tmp") and not failed:
            failed.append(src)
            raise OSError(errno.EIO, "Input/output error", str(dst))
        return real(src, dst, *a, **kw)

    monkeypatch.setattr(output.os, "replace", failing)
    one_error(capsys, *SMALL, "--render", "bands", "--out", str(prefix), code=1, has="Input/output error")
    monkeypatch.undo()
    assert failed and outputs(prefix) == old  # the .npy renamed before the failure was rolled back too
    assert not temporaries(tmp_path)


# full disk, permissions --------------------------------------------------------------


def enospc(*a, **kw):
    raise OSError(errno.ENOSPC, "No space left on device")


def test_disk_full_while_saving_tiles_keeps_the_finished_ones(tmp_path, capsys, monkeypatch, done):
    real, calls = tilestore._write_atomic, []

    def filling(path, data, fsync):
        calls.append(path)
        if len([c for c in calls if c.name.endswith(".tile")]) > 4:
            enospc()
        return real(path, data, fsync)

    monkeypatch.setattr(tilestore, "_write_atomic", filling)
    prefix = tmp_path / "m"
    line = one_error(capsys, *SMALL, "--out", str(prefix), code=1)
    assert "No space left" in line and "finished tiles are kept" in line
    kept = len(tile_files(prefix))
    assert 4 <= kept < 9 and not temporaries(tmp_path) and not any(Path(str(prefix) + s).exists() for s in OUTS)
    monkeypatch.undo()
    rc, lines = run(capsys, *SMALL[:-1], "--out", str(prefix))
    assert rc == 0 and any(f"resuming, {kept} of 9" in x for x in lines), lines
    assert outputs(prefix)[".npy"] == done[1][".npy"]


@pytest.mark.parametrize("where", ["png", "npy", "pyramid", "json"])
def test_disk_full_while_writing_outputs(tmp_path, capsys, monkeypatch, done, where):
    prefix = copy_run(done, tmp_path)
    old = outputs(prefix)
    if where == "png":
        monkeypatch.setattr(pyramid.PngStreamWriter, "write_rows", enospc)
    elif where == "pyramid":
        monkeypatch.setattr(pyramid.DeepZoomWriter, "_emit", enospc)
    elif where == "npy":
        monkeypatch.setattr(pyramid.np.lib.format, "write_array_header_1_0", enospc)
    else:
        real = os.fsync
        monkeypatch.setattr(pyramid.os, "fsync", lambda fd: enospc() if os.fstat(fd).st_size < 2000 else real(fd))
    one_error(capsys, *SMALL, "--render", "bands", "--pyramid", "on", "--out", str(prefix), code=1,
              has="No space left")
    monkeypatch.undo()
    assert outputs(prefix) == old and not temporaries(tmp_path)
    assert not Path(str(prefix) + ".dzi").exists() and not Path(str(prefix) + "_files").exists()
    assert len(tile_files(prefix)) == 9


def test_permission_denied_is_one_line(tmp_path, capsys, monkeypatch):
    def denied(*a, **kw):
        raise PermissionError(errno.EACCES, "Permission denied", str(tmp_path / "m.tiles"))

    monkeypatch.setattr(tilestore.TileStore, "_write_manifest", denied)
    one_error(capsys, *SMALL, "--out", str(tmp_path / "m"), code=1, has="Permission denied")


def test_disk_full_while_writing_the_atlas_and_the_bench_report(tmp_path, capsys, monkeypatch):
    from dpwarp import atlas as atlas_mod

    base = ["--res", "8", "--t-max", "2", "--dt", "0.05", "--device", "cpu", "--quiet", "--sweep", "m2/m1=1,2"]
    assert atlas([*base, "--out", str(tmp_path / "a")]) == 0
    before = {p.name: p.stat().st_mtime_ns for p in tmp_path.rglob("*")}
    monkeypatch.setattr(atlas_mod, "_npy_bytes", enospc)
    one_error(capsys, *base, "--out", str(tmp_path / "a"), cmd=atlas, code=1, has="No space left")
    assert {p.name: p.stat().st_mtime_ns for p in tmp_path.rglob("*")} == before  # the old atlas is untouched
    monkeypatch.undo()
    # the report writer the benchmark uses: all or nothing
    with pytest.raises(OSError):
        output.write_outputs(tmp_path / "bench", {".json": lambda p: output.write_json(p, {"a": 1}), ".png": enospc})
    assert not list(tmp_path.glob("bench*")) and not temporaries(tmp_path)


# damaged or foreign work folders -----------------------------------------------------


def test_corrupt_tile_of_a_sensitivity_map_is_recomputed(tmp_path, capsys):
    prefix = tmp_path / "e"
    args = [*SMALL[:-1], "--map", "energy", "--out", str(prefix)]
    assert run(capsys, *args)[0] == 0
    ref = {s: Path(str(prefix) + s).read_bytes() for s in (".npy", ".status.npy")}
    victim = tile_files(prefix)[4]
    b = bytearray(victim.read_bytes())
    b[-3] ^= 0x01  # in the status payload: only the checksum notices
    victim.write_bytes(bytes(b))
    rc, lines = run(capsys, *args)
    assert rc == 0 and any("damaged" in x for x in lines), lines
    assert {s: Path(str(prefix) + s).read_bytes() for s in ref} == ref


@pytest.mark.parametrize("damage", ["manifest []", "manifest folder", "manifest bad tile", "tiles is a file",
                                    "lock is a folder", "tile is a folder", "manifest deleted"])
def test_damaged_work_folder(tmp_path, capsys, done, damage):
    prefix = copy_run(done, tmp_path)
    folder = Path(str(prefix) + ".tiles")
    manifest = folder / "manifest.json"
    if damage == "manifest []":
        manifest.write_text("[]")
    elif damage == "manifest folder":
        manifest.unlink()
        manifest.mkdir()
    elif damage == "manifest bad tile":
        m = json.loads(manifest.read_text())
        m["tile_size"] = "8"
        manifest.write_text(json.dumps(m))
    elif damage == "tiles is a file":
        import shutil

        shutil.rmtree(folder / "tiles")
        (folder / "tiles").write_text("x")
    elif damage == "lock is a folder":
        (folder / "lock").unlink(missing_ok=True)
        (folder / "lock").mkdir()
    elif damage == "tile is a folder":
        tile_files(prefix)[3].unlink()
        (folder / "tiles" / "000003.tile").mkdir()
    elif damage == "manifest deleted":
        manifest.unlink()
    if damage.startswith("manifest") and damage != "manifest deleted" or damage == "tiles is a file":
        line = one_error(capsys, *SMALL, "--out", str(prefix), code=2, has="--out")
        assert str(folder) in line
        if damage == "tiles is a file":
            return
        # the advised --force rebuilds the manifest from the tiles' headers: they belong to this run
        assert "--force" in line
        rc, lines = run(capsys, *SMALL[:-1], "--force", "--out", str(prefix))
        assert rc == 0, lines
        assert any(f"kept the 9 tiles" in x and "unreadable" in x for x in lines), lines
        assert not any("none of its" in x or "deleted" in x for x in lines), lines
        assert any("reused" in x for x in lines), lines
        assert outputs(prefix)[".npy"] == done[1][".npy"] and json.loads(manifest.read_text())["format"]
        return
    rc, lines = run(capsys, *SMALL[:-1], "--out", str(prefix))
    assert rc == 0, lines
    computed = {"lock is a folder": 0, "tile is a folder": 1, "manifest deleted": 0}[damage]
    assert any(f"{computed} of 9 tiles computed now" in x or (computed == 0 and "reused" in x) for x in lines), lines
    if damage == "manifest deleted":
        assert any("kept the 9 tiles" in x for x in lines), lines
    assert outputs(prefix)[".npy"] == done[1][".npy"]


def test_a_deleted_manifest_with_a_new_tile_size_says_what_it_discards(tmp_path, capsys, done):
    prefix = copy_run(done, tmp_path)
    (Path(str(prefix) + ".tiles") / "manifest.json").unlink()
    rc, lines = run(capsys, *[a if a != "8" else "12" for a in SMALL[:-1]], "--out", str(prefix))
    assert rc == 0 and any("discarded" in x for x in lines), lines
    assert not any("none of its" in x for x in lines), lines  # they did belong to the run, at another tiling


@pytest.mark.parametrize("force", [False, True])
def test_a_missing_manifest_keeps_the_tiles_of_this_run_with_or_without_force(tmp_path, capsys, done, force):
    prefix = copy_run(done, tmp_path)
    (Path(str(prefix) + ".tiles") / "manifest.json").unlink()
    rc, lines = run(capsys, *SMALL[:-1], *(["--force"] if force else []), "--out", str(prefix))
    assert rc == 0 and any("missing; kept the 9 tiles" in x for x in lines), lines
    assert not any("none of its" in x for x in lines), lines


def test_a_damaged_manifest_and_force_delete_only_foreign_tiles(tmp_path, capsys, done):
    prefix = copy_run(done, tmp_path)
    folder = Path(str(prefix) + ".tiles")
    (folder / "manifest.json").write_text("[]")
    other = tmp_path / "other"
    assert flipmap([*SMALL, "--t-max", "2", "--out", str(other)]) == 0  # tiles of another run, moved in
    for t in tile_files(prefix)[:3]:
        t.unlink()
    import shutil

    for t in tile_files(other)[:3]:
        shutil.copy(t, folder / "tiles" / t.name)
    rc, lines = run(capsys, *SMALL[:-1], "--force", "--out", str(prefix))
    assert rc == 0, lines
    assert any("deleted 3 tiles of another run" in x for x in lines), lines
    assert any("kept the 6 tiles" in x for x in lines) and any("3 of 9 tiles computed now" in x for x in lines), lines
    assert outputs(prefix)[".npy"] == done[1][".npy"]


def _deep(n=100_000):
    return "[" * n + "]" * n


def test_deeply_nested_manifest_or_tile_header_is_a_damaged_file(tmp_path, capsys, done):
    import hashlib
    import struct

    prefix = copy_run(done, tmp_path)
    manifest = Path(str(prefix) + ".tiles") / "manifest.json"
    good = manifest.read_text()
    manifest.write_text(_deep())
    line = one_error(capsys, *SMALL, "--out", str(prefix), code=2, has="--out")
    assert "nested too deeply" in line and str(manifest) in line
    manifest.write_text(good)
    # a tile whose (checksummed) header is deep JSON: damaged, deleted and recomputed
    hb = _deep(50_000).encode()
    tile_files(prefix)[2].write_bytes(struct.pack("<8sI32s", tilestore.MAGIC, len(hb), hashlib.sha256(hb).digest()) + hb)
    rc, lines = run(capsys, *SMALL[:-1], "--out", str(prefix))
    assert rc == 0 and any("damaged" in x and "nested too deeply" in x for x in lines), lines
    assert any("1 of 9 tiles computed now" in x for x in lines), lines
    assert outputs(prefix)[".npy"] == done[1][".npy"]


# atlas data ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def saved_atlas(tmp_path_factory):
    d = tmp_path_factory.mktemp("atlas")
    assert atlas(["--res", "8", "--t-max", "2", "--dt", "0.05", "--device", "cpu", "--quiet", "--sweep", "m2/m1=1,2",
                  "--out", str(d / "a")]) == 0
    return d / "a.atlas"


def _edit(meta, change):
    if change == "list":
        return []
    meta = json.loads(json.dumps(meta))
    if change == "no rows":
        del meta["rows"]
    elif change == "unknown key":
        meta["colour"] = "blue"
    elif change == "rows 0":
        meta["rows"] = 0
    elif change == "no panels":
        meta["panels"] = []
    elif change == "panel outside":
        meta["panels"][0]["file"] = "../../etc/passwd"
    elif change == "panel absolute":
        meta["panels"][0]["file"] = "/tmp/x"
    elif change == "render unknown":
        meta["render"]["size"] = 3
    elif change == "render bad":
        meta["render"]["panel"] = "big"
    elif change == "panels not a list":
        meta["panels"] = {"file": "panel_000"}
    elif change == "rows bool":
        meta["rows"] = True
    return meta


@pytest.mark.parametrize("change", ["list", "no rows", "unknown key", "rows 0", "no panels", "panel outside",
                                    "panel absolute", "render unknown", "render bad", "panels not a list", "rows bool",
                                    "not json", "panel params", "deep atlas.json", "deep panel json"])
def test_malformed_atlas_data_is_one_line(tmp_path, capsys, saved_atlas, change):
    import shutil

    folder = tmp_path / "a.atlas"
    shutil.copytree(saved_atlas, folder)
    meta = json.loads((folder / "atlas.json").read_text())
    if change == "not json":
        (folder / "atlas.json").write_text("{")
    elif change == "deep atlas.json":
        (folder / "atlas.json").write_text(_deep())
    elif change == "deep panel json":
        (folder / "panel_000.json").write_text('{"params": ' + _deep() + "}")
    elif change == "panel params":
        pm = json.loads((folder / "panel_000.json").read_text())
        pm["params"]["res"] = "8"
        (folder / "panel_000.json").write_text(json.dumps(pm))
    else:
        (folder / "atlas.json").write_text(json.dumps(_edit(meta, change)))
    one_error(capsys, "--from-data", str(folder), "--out", str(tmp_path / "b"), cmd=atlas, code=2, has="--from-data")
    assert not (tmp_path / "b.png").exists()


# threads and the process umask -----------------------------------------------------------


def test_saves_from_threads_never_touch_the_process_umask(tmp_path, monkeypatch):
    old = os.umask(0o027)
    try:
        def forbidden(*a):
            raise AssertionError("os.umask called while worker threads write files")

        monkeypatch.setattr(os, "umask", forbidden)
        store = TileStore.open(tmp_path / "m.tiles", KEY, 24, 4)
        ts = [threading.Thread(target=lambda t=t: store.save(t, np.zeros((t.rows, t.cols)),
                                                               np.zeros((t.rows, t.cols), np.int32), 1))
              for t in store.tiles]
        for th in ts:
            th.start()
        for th in ts:
            th.join()
        assert store.n_done == 36
        store.close()
        modes = {oct(p.stat().st_mode & 0o777) for p in (tmp_path / "m.tiles" / "tiles").iterdir()}
        assert modes == {oct(0o640)}
        output.write_bytes(tmp_path / "x.bin", b"x")
        assert (tmp_path / "x.bin").stat().st_mode & 0o777 == 0o640
    finally:
        monkeypatch.undo()
        os.umask(old)


# the Python API ------------------------------------------------------------------------


def test_api_refuses_bad_workers_and_tile_size():
    from dpwarp import ParamError, RunParams, compute_flip_map

    p = RunParams(res=4, t_max=1.0, dt=0.1)
    for kw in ({"workers": -1}, {"workers": 0}, {"workers": 1.5}, {"workers": True}, {"tile_size": 0},
               {"tile_size": "8"}):
        with pytest.raises(ParamError) as e:
            compute_flip_map(p, device="cpu", **kw)
        assert e.value.argument == next(iter(kw)), kw


def test_api_refuses_a_map_that_cannot_fit_in_memory(monkeypatch):
    from dpwarp import ParamError, RunParams, compute_flip_map, memory

    monkeypatch.setattr(memory, "available_memory", lambda: 1 << 30)
    with pytest.raises(ParamError, match="GiB") as e:
        compute_flip_map(RunParams(res=16384, t_max=1.0, dt=0.1), device="cpu")  # 3 GiB of map
    assert e.value.argument == "keep_map"
    with pytest.raises(ParamError, match="GiB") as e:
        compute_flip_map(RunParams(res=16384, t_max=1.0, dt=0.1), device="cpu", tile_size=1)
    assert e.value.argument == "tile_size"


def test_integrate_splits_runs_longer_than_an_int32_step_count(monkeypatch):
    from dpwarp import trajectory

    y0 = np.array([[1.0, 2.0, 0.0, 0.0], [0.5, -0.3, 0.1, 0.0]])
    ref = trajectory.integrate("point", y0, 2.0, 0.01)  # 200 steps in one launch
    monkeypatch.setattr(trajectory, "MAX_LAUNCH_STEPS", 7)
    assert np.array_equal(trajectory.integrate("point", y0, 2.0, 0.01), ref)  # 28 launches, same bits
    monkeypatch.undo()
    launched = []
    monkeypatch.setattr(trajectory.wp, "launch", lambda kernel, dim, inputs, device: launched.append(inputs[2]))
    n = 2**31 + 5
    trajectory.integrate("point", y0, float(n), 1.0)
    assert sum(launched) == n and max(launched) <= 2**31 - 1
    with pytest.raises(ValueError, match="model"):
        trajectory.integrate("triple", y0, 1.0, 0.1)


@pytest.mark.parametrize("bad, argument", [
    ({"t": 1e300}, "dt"),  # 1e302 steps: refused, not an OverflowError or a hang
    ({"t": 1e300, "dt": 1e-10}, "dt"),
    ({"t": float("nan")}, "t"),
    ({"t": -1.0}, "t"),
    ({"dt": 0.0}, "dt"),
    ({"constants": (1.0, 1.0, 1.0)}, "constants"),  # short
    ({"constants": (0.0, 0.0, 1.0, 1.0, 9.81)}, "constants"),  # zero masses: was a silent NaN
    ({"constants": (1.0, 1.0, 1.0, 1.0, float("inf"))}, "constants"),
    ({"constants": (1.0, 1e200, 1.0, 1.0, 9.81)}, "constants"),  # m2/m1 = 1e200 overflows the coefficients
    ({"constants": "abc"}, "constants"),
    ({"y0": [[1.0, 2.0]]}, "y0"),
    ({"y0": [["a", "b", "c", "d"]]}, "y0"),
    ({"model": "triple"}, "model"),
    ({"integrator": "euler9"}, "integrator"),
    ({"precision": "half"}, "precision"),
])
def test_integrate_refuses_bad_arguments_with_a_param_error_naming_them(bad, argument):
    from dpwarp import ParamError, trajectory

    kw = {"model": "point", "y0": np.array([[1.0, 2.0, 0.0, 0.0]]), "t": 1.0, "dt": 0.1, **bad}
    with pytest.raises(ParamError) as e:
        trajectory.integrate(**kw)
    assert e.value.argument == argument and str(e.value).startswith(argument + ": "), str(e.value)


def test_the_other_physics_functions_refuse_bad_constants_too():
    from dpwarp import ParamError, trajectory

    y = np.array([[1.0, 2.0, 0.0, 0.0]])
    for fn in (trajectory.derivatives, trajectory.energies):
        with pytest.raises(ParamError) as e:
            fn("point", y, (1.0, 0.0, 1.0, 1.0, 9.81))
        assert e.value.argument == "constants"
    with pytest.raises(ParamError) as e:
        trajectory.integrate_adaptive("point", y, 1.0, (1.0, 1.0), "dop853")
    assert e.value.argument == "constants"
    with pytest.raises(ParamError) as e:
        trajectory.integrate_adaptive("point", y, float("inf"))
    assert e.value.argument == "t"


def test_huge_or_tiny_equal_masses_integrate_as_unit_masses():
    from dpwarp import trajectory
    from dpwarp.map_jobs import energy_scale
    from dpwarp.maps import MapOptions
    from dpwarp.params import RunParams

    y0 = np.array([[1.0, 2.0, 0.0, 0.0], [2.9, -0.4, 0.3, 0.0]])
    unit = trajectory.integrate("point", y0, 3.0, 0.01, (1.0, 1.0, 1.0, 1.0, 9.81))
    for m in (1e200, 1e-200):
        y = trajectory.integrate("point", y0, 3.0, 0.01, (m, m, 1.0, 1.0, 9.81))
        assert np.isfinite(y).all() and np.array_equal(y, unit)
    # energies keep the given masses; the energy map's absolute scale converts back to them
    p = RunParams(model="point", m1=1e200, m2=1e200, time_unit="seconds", l1=1.0, l2=1.0)
    e_given = trajectory.energies("point", unit, (1e200, 1e200, 1.0, 1.0, 9.81))
    e_integrated = trajectory.energies("point", unit, p.physical_constants())
    scale = energy_scale(p, MapOptions(energy_scale="absolute"))
    np.testing.assert_allclose(e_integrated / scale, e_given, rtol=1e-14)
    assert energy_scale(RunParams(), MapOptions(energy_scale="absolute")) == 1.0


@pytest.mark.parametrize("m", ["1e200", "1e-200"])
def test_huge_or_tiny_equal_masses_give_the_unit_mass_map(tmp_path, capsys, done, m):
    """Only m2/m1 matters: a map of equal masses of any size is the unit-mass map, bit for bit
    (1e200 masses gave an all-NaN map: a b of the mass matrix overflowed)."""
    prefix = tmp_path / "h"
    rc, lines = run(capsys, *SMALL, "--m1", m, "--m2", m, "--out", str(prefix))
    assert rc == 0, lines
    assert outputs(prefix)[".npy"] == done[1][".npy"]
    assert np.isfinite(np.load(str(prefix) + ".npy")).any()


def test_masses_whose_ratio_overflows_are_refused(tmp_path, capsys):
    line = one_error(capsys, *SMALL, "--m2", "1e200", "--out", str(tmp_path / "x"), code=2, has="--m2")
    assert "m2/m1" in line and not list(tmp_path.iterdir())


# output names and temporaries ----------------------------------------------------------


def _dead_pid() -> int:
    """A process id no process has: above the kernel's largest."""
    return int(Path("/proc/sys/kernel/pid_max").read_text()) + 1


@pytest.mark.parametrize("cmd", ["flipmap", "atlas", "animate"])
def test_an_output_name_too_long_for_the_file_system_is_bad_input(tmp_path, capsys, cmd):
    name = str(tmp_path / ("n" * 300))
    if cmd == "flipmap":
        one_error(capsys, *SMALL, "--out", name, code=2, has="--out")
    elif cmd == "atlas":
        one_error(capsys, "--res", "8", "--t-max", "1", "--device", "cpu", "--quiet", "--out", name, cmd=atlas,
                  code=2, has="--out")
    else:
        from dpwarp.cli.animate import main as animate

        line = one_error(capsys, "--res", "16", "--t-max", "1", "--quiet", "--out", name + ".mp4", cmd=animate, code=2,
                         has="--out")
        assert "shorter" in line
    assert not list(tmp_path.iterdir())


def test_a_killed_runs_temporaries_are_removed_by_the_next_run(tmp_path, capsys):
    """The temporaries of every output (the figure's too) of a run whose process is gone are
    deleted; a live run's and other outputs' are kept."""
    prefix = tmp_path / "m"
    tag = output.temp_tag(prefix)
    dead, live = _dead_pid(), os.getppid()
    stale = [tmp_path / f".m{s}.dpw-{tag}-{dead}-0000000{i}.tmp" for i, s in enumerate((".figure.png", ".npy", ".json"))]
    keep = [tmp_path / f".m.figure.png.dpw-{tag}-{live}-0000000a.tmp",  # a run still going
            tmp_path / f".m2.figure.png.dpw-{output.temp_tag(tmp_path / 'm2')}-{dead}-0000000b.tmp"]  # not ours
    for p in stale + keep:
        p.write_bytes(b"partial")
    assert run(capsys, *SMALL, "--figure", "--out", str(prefix))[0] == 0
    assert not any(p.exists() for p in stale) and all(p.exists() for p in keep)
    assert Path(str(prefix) + ".figure.png").is_file()


def test_temporaries_carry_the_writing_process(tmp_path):
    fd, path = output.create_temp(tmp_path, "x.npy", "abcd0123")
    os.close(fd)
    assert path.name.startswith(f".x.npy.dpw-abcd0123-{os.getpid()}-")
    assert output.remove_stale(tmp_path, ["x.npy"], "abcd0123") == 0 and path.exists()  # this process is alive
    dead = path.with_name(path.name.replace(f"-{os.getpid()}-", f"-{_dead_pid()}-"))
    path.rename(dead)
    assert output.remove_stale(tmp_path, ["x.npy"], "abcd0123") == 1 and not dead.exists()


# messages that promise only what is true ------------------------------------------------


def test_interrupts_promise_a_resume_only_where_tiles_are_kept(tmp_path, capsys, monkeypatch):
    from dpwarp import atlas as atlas_mod
    from dpwarp.cli import atlas as atlas_cli

    def interrupted(*a, **kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(atlas_cli, "compute_atlas", interrupted)
    rc, lines = run(capsys, "--res", "8", "--t-max", "1", "--device", "cpu", "--quiet", "--out", str(tmp_path / "a"),
                    cmd=atlas)
    assert rc == 130 and len(lines) == 1 and "interrupted" in lines[0], lines
    assert "resume" not in lines[0] and "tiles" not in lines[0]
    monkeypatch.setattr(tilestore.TileStore, "save", interrupted)
    rc, lines = run(capsys, *SMALL, "--out", str(tmp_path / "m"))
    assert rc == 130 and len(lines) == 1 and "resume" in lines[0], lines
    monkeypatch.undo()
    monkeypatch.setattr(atlas_mod, "_npy_bytes", enospc)
    line = one_error(capsys, "--res", "8", "--t-max", "1", "--device", "cpu", "--quiet", "--out", str(tmp_path / "a"),
                     cmd=atlas, code=1, has="No space left")
    assert "tiles" not in line
    assert not [p for p in tmp_path.iterdir() if p.name.startswith("a")]


# options that would be silently dropped or wrongly blamed --------------------------------


def test_bands_with_a_colormap_is_refused(tmp_path, capsys):
    line = one_error(capsys, *SMALL, "--render", "bands", "--colormap", "magma", "--out", str(tmp_path / "m"), code=2,
                     has="--colormap")
    assert "bands" in line and not list(tmp_path.iterdir())


def test_rtol_is_ignored_by_rk4_and_checked_for_adaptive_steps(tmp_path, capsys, done):
    prefix = copy_run(done, tmp_path)
    rc, lines = run(capsys, *SMALL[:-1], "--rtol", "0", "--out", str(prefix))
    assert rc == 0 and any("reused" in x for x in lines), lines  # the same run: its tiles are reused
    one_error(capsys, *SMALL, "--integrator", "dopri54", "--rtol", "0", "--out", str(tmp_path / "a"), code=2,
              has="--rtol")


def test_a_centre_outside_the_circle_is_blamed_on_center(tmp_path, capsys):
    one_error(capsys, *SMALL, "--center", "1e308,0", "--out", str(tmp_path / "m"), code=2, has="--center")
    one_error(capsys, *SMALL, "--center", "1,0", "--span", "2.5", "--out", str(tmp_path / "m"), code=2, has="--span")
