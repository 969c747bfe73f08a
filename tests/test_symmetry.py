"""Half the work by symmetry: a point-symmetric map integrated on its top half and mirrored
is the map integrated on every pixel, bit for bit, through the API, the tile store and the
command (odd and even sizes, several tiles, resumed); anything that breaks the symmetry
(start velocities, an off-centre window, a +δ0 twin, fast math) integrates every pixel.

The runs reuse the kernel variants the rest of the default suite builds (rk4, the flip map
of both precisions, the sensitivity maps in float64); other solvers and precisions are in
the variant matrix (``-m matrix``).
"""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dpwarp.cli.flipmap import entry as flipmap_entry
from dpwarp.flipmap import FlipTile, compute_flip_map
from dpwarp.grid import Tile, mirror_tiles, mirror_weight, tiles
from dpwarp.kinds import FLIP, KIND_NAMES, MapKind, NoOptions, mirror_refusal
from dpwarp.maps import MapOptions, compute_map
from dpwarp.params import RunParams
from dpwarp.pyramid import assemble
from dpwarp.tilestore import CorruptTile, StoreError, TileStore

ROOT = Path(__file__).resolve().parents[1]


def mirrored(a):
    return a[::-1, ::-1]


def varied(r):
    """The map is not uniform (a wrong reflection would show)."""
    finite = r.values[np.isfinite(r.values)]
    return np.unique(r.status).size > 1 or (finite.size > 1 and np.ptp(finite) > 0)


# ------------------------------------------------------------------------------ geometry


@pytest.mark.parametrize("res", range(1, 12))
@pytest.mark.parametrize("ts", [1, 2, 3, 5, 16])
def test_mirror_tiles_and_their_reflections_cover_every_pixel_once(res, ts):
    cover = np.zeros((res, res), dtype=int)
    for k, t in enumerate(mirror_tiles(res, ts)):
        assert t.index == k and 1 <= t.rows <= ts and 1 <= t.cols <= ts
        rs, cs = t.slices
        cover[rs, cs] += 1
        if mirror_weight(res, t) == 2:
            cover[res - t.row0 - t.rows: res - t.row0, res - t.col0 - t.cols: res - t.col0] += 1
        else:  # the middle row of an odd size: its own reflection, computed whole
            assert res % 2 and t.rows == 1 and t.row0 == res // 2
    assert (cover == 1).all()
    assert sum(t.pixels * mirror_weight(res, t) for t in mirror_tiles(res, ts)) == res * res


def test_which_runs_may_be_mirrored():
    p = RunParams(res=16, span1=2.5, span2=2.5)
    for kind in KIND_NAMES:
        assert mirror_refusal(kind, p) is None, kind
    assert "twin-offset plus" in mirror_refusal("horizon", p, MapOptions(twin_offset="plus"))
    assert "twin-offset plus" in mirror_refusal("ftle", p, MapOptions(ftle_method="twin", twin_offset="plus"))
    assert mirror_refusal("ftle", p, MapOptions(twin_offset="plus")) is None  # the tangent has no twin
    assert mirror_refusal("trust", p, MapOptions(trust_on="state")) is None
    assert mirror_refusal("flip", RunParams(model="triple", res=16, span1=2.5, span2=2.5, plane=(1, 3))) is None
    assert "fixed start angles" in mirror_refusal("flip", RunParams(model="triple", res=16, span1=2.5, span2=2.5,
                                                                    fixed=(0.5,)))
    for change, why in ((dict(omega1=0.5), "velocities"), (dict(omega2=-1e-300), "velocities"),
                        (dict(center1=0.25), "centred"), (dict(center2=-1e-9), "centred"),
                        (dict(fast_math=True), "--fast-math")):
        assert why in mirror_refusal("flip", p.replace(**change)), change
    # a kind that declares no symmetry is never mirrored, nor a system from a file
    undeclared = dataclasses.replace(FLIP, mirror=MapKind.__dataclass_fields__["mirror"].default)
    assert undeclared.mirror(NoOptions()) is not None


TILTED = '''
"""Two rods under gravity and a torque k on the first: V has a term odd in a."""
import sympy as sp

q = sp.symbols("a b", real=True)
w = sp.symbols("wa wb", real=True)
k = sp.Symbol("k", positive=True)
params = {k: 0.3}
T = (w[0] ** 2 + w[1] ** 2 + w[0] * w[1] * sp.cos(q[0] - q[1])) / 2
V = -2 * sp.cos(q[0]) - sp.cos(q[1]) + k * q[0]
'''


def test_a_system_from_a_file_is_never_mirrored(tmp_path):
    path = tmp_path / "tilted.py"
    path.write_text(TILTED)
    p = RunParams(model=str(path), res=8, span1=2.5, span2=2.5)
    assert "its own Lagrangian" in mirror_refusal("flip", p)


@pytest.mark.parametrize("precision", ["float64", "float32"])
@pytest.mark.parametrize("res", [7, 8])
def test_the_device_starts_mirrored_pixels_at_exactly_opposite_angles(precision, res, device):
    """What the mirror rests on, read from the device's own initial states, in the
    precision of the run: not assumed from the window's numbers."""
    p = RunParams(res=res, precision=precision, span1=2.9, span2=1.3, t_max=1.0, dt=0.5)
    assert mirror_refusal("flip", p) is None
    job = FlipTile(p, Tile(0, 0, 0, res, res), device)
    job.start()
    z = job.states()
    assert np.array_equal(mirrored(z), -z) and np.unique(z[..., 0]).size == res
    off = FlipTile(p.replace(center1=0.1, span1=2.8), Tile(0, 0, 0, res, res), device)
    off.start()
    assert not np.array_equal(mirrored(off.states()[..., 0]), -off.states()[..., 0])


# ------------------------------------------------------------------------------ the maps


CASES = [("flip", "rod", "float64", {}), ("flip", "rod", "float32", {}), ("ftle", "rod", "float64", {}),
         ("ftle", "point", "float64", dict(ftle_method="twin")), ("horizon", "rod", "float64", {}),
         ("energy", "rod", "float64", {}), ("trust", "rod", "float64", {}),
         # other systems on the one driver: the triple pendulum, the generated two-link equations
         ("flip", "triple", "float64", {}), ("flip", "point", "float64", dict(generated=True))]
PARAM_FIELDS = ("generated",)


@pytest.mark.parametrize("res", [13, 12])
@pytest.mark.parametrize("case", CASES, ids=["-".join(c[:3]) + "".join(f"-{k}" for k in c[3]) for c in CASES])
def test_the_mirrored_map_is_the_full_map_bitwise(case, res, device):
    kind, model, precision, opts = case
    p = RunParams(model=model, precision=precision, res=res, t_max=60.0 if kind == "horizon" else 20.0, dt=0.02,
                  **{k: v for k, v in opts.items() if k in PARAM_FIELDS})
    opts = {k: v for k, v in opts.items() if k not in PARAM_FIELDS}
    full = compute_map(kind, p, MapOptions(**opts), device, tile_size=4)
    half = compute_map(kind, p, MapOptions(**opts), device, tile_size=4, symmetry=True)
    assert half.mirrored and not full.mirrored and varied(full)
    assert half.values.tobytes() == full.values.tobytes() and half.status.tobytes() == full.status.tobytes()
    # honest counts: the steps integrated, and those of the pixels covered
    assert full.covered_steps == full.pendulum_steps == half.covered_steps
    assert 0 < half.pendulum_steps < full.pendulum_steps
    assert half.tiles_computed == len(mirror_tiles(res, 4)) < len(tiles(res, 4))


@pytest.mark.parametrize("change", [dict(omega1=0.3), dict(center1=0.2), dict(center2=-0.1)])
def test_an_asymmetric_grid_integrates_every_pixel(change, device):
    p = RunParams(res=12, t_max=5.0, dt=0.02, span1=2.5, span2=2.5, **change)
    r = compute_flip_map(p, device, symmetry=True, tile_size=4)
    full = compute_flip_map(p, device, tile_size=4)
    assert not r.mirrored and r.pendulum_steps == r.covered_steps == full.pendulum_steps
    assert r.values.tobytes() == full.values.tobytes()
    assert not np.array_equal(full.values, mirrored(full.values), equal_nan=True)  # a mirror would be wrong


def test_a_plus_twin_integrates_every_pixel(device):
    p = RunParams(model="rod", res=12, t_max=60, dt=0.01)
    plus = MapOptions(twin_offset="plus")
    r = compute_map("horizon", p, plus, device, symmetry=True)
    full = compute_map("horizon", p, plus, device)
    assert not r.mirrored and r.values.tobytes() == full.values.tobytes()
    assert not np.array_equal(full.values, mirrored(full.values), equal_nan=True)


@pytest.mark.matrix
@pytest.mark.parametrize("kind, model, precision, integrator, opts", [
    ("flip", "point", "float32", "rk4", {}),
    ("flip", "rod", "float64", "dopri54", {}),
    ("ftle", "point", "float32", "rk4", dict(ftle_method="twin", delta0=1e-3)),
    ("horizon", "point", "float32", "rk4", dict(delta0=1e-3, tol=3e-2)),
    ("horizon", "rod", "float64", "dopri54", {}),
    ("energy", "point", "float32", "rk4", {}),
    ("trust", "rod", "float64", "rk4", dict(trust_on="state")),
    ("trust", "rod", "float32", "rk4", dict(trust_ref="fp64")),
])
def test_the_mirrored_map_is_the_full_map_bitwise_across_the_matrix(kind, model, precision, integrator, opts, device):
    p = RunParams(model=model, precision=precision, integrator=integrator, res=13,
                  t_max=60.0 if kind == "horizon" else 20.0, dt=0.02)
    full = compute_map(kind, p, MapOptions(**opts), device, tile_size=4)
    half = compute_map(kind, p, MapOptions(**opts), device, tile_size=4, symmetry=True)
    assert half.mirrored and varied(full)
    assert half.values.tobytes() == full.values.tobytes() and half.status.tobytes() == full.status.tobytes()
    assert half.covered_steps == full.pendulum_steps > half.pendulum_steps


# ------------------------------------------------------------------------------ the tile store

KEY = {"map": "test", "symmetry": "mirror"}


def _symmetric_map(res, seed=1):
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(res, res))
    v[rng.random((res, res)) < 0.2] = np.nan
    s = rng.integers(0, 5, size=(res, res)).astype(np.int32)
    m = res // 2
    v[res - m:], s[res - m:] = mirrored(v[:m]), mirrored(s[:m])
    return v, s


def _render(v, s):
    img = np.zeros(v.shape + (3,), dtype=np.uint8)
    img[..., 0] = np.nan_to_num(v * 40 + 128, nan=0).clip(0, 255).astype(np.uint8)
    img[..., 1] = s * 50
    return img


def _files(prefix):
    d = Path(prefix).parent
    return {p.relative_to(d).as_posix(): p.read_bytes() for p in sorted(d.rglob("*"))
            if p.is_file() and ".tiles" not in p.as_posix()}


@pytest.mark.parametrize("res", [11, 10])
def test_a_mirrored_store_reads_back_the_whole_map(tmp_path, res):
    v, s = _symmetric_map(res)
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    with TileStore.open(tmp_path / "a" / "m.tiles", KEY, res, tile_size=3, mirror=True) as half, \
            TileStore.open(tmp_path / "b" / "m.tiles", KEY, res, tile_size=3) as full:
        for st in (half, full):
            for t in st.tiles:
                st.save(t, v[t.slices], s[t.slices], steps=3 * t.pixels)
        assert len(half.tiles) < len(full.tiles)
        slabs = list(half.iter_slabs(max_bytes=2 * res * 8))  # two rows a slab
        assert [r0 for r0, _, _ in slabs] == sorted({r0 for r0, _, _ in slabs})
        assert np.concatenate([x for _, x, _ in slabs]).tobytes() == v.tobytes()
        assert np.concatenate([x for _, _, x in slabs]).tobytes() == s.tobytes()
        a, b = half.stats(), full.stats()
        assert (a.finite_count, a.status_counts, a.finite_min, a.finite_max) == \
               (b.finite_count, b.status_counts, b.finite_min, b.finite_max)
        assert a.pixels_covered == b.pixels_covered == b.pixels_computed == res * res
        assert a.pixels_computed == (res // 2 + res % 2) * res and a.steps == 3 * a.pixels_computed
        assert a.covered_steps == b.steps == b.covered_steps == 3 * res * res
        assemble(half, tmp_path / "a" / "m", _render, status_npy=True, pyramid=True)
        assemble(full, tmp_path / "b" / "m", _render, status_npy=True, pyramid=True)
    got, want = _files(tmp_path / "a" / "m"), _files(tmp_path / "b" / "m")
    assert got == want and "m.npy" in got and "m_files/0/0_0.png" in got
    assert np.load(tmp_path / "a" / "m.npy").tobytes() == v.tobytes()
    manifest = json.loads((tmp_path / "a" / "m.tiles" / "manifest.json").read_text())
    assert "mirror" in manifest and "mirror" not in json.loads((tmp_path / "b" / "m.tiles" / "manifest.json").read_text())
    with pytest.raises(StoreError, match="mirror"):  # the same key, opened unmirrored
        TileStore.open(tmp_path / "a" / "m.tiles", KEY, res, tile_size=3)


def test_a_tile_damaged_before_its_reflection_is_read_is_caught(tmp_path):
    res = 10
    v, s = _symmetric_map(res)
    with TileStore.open(tmp_path / "m.tiles", KEY, res, tile_size=5, mirror=True) as st:
        for t in st.tiles:
            st.save(t, v[t.slices], s[t.slices], steps=1)
        slabs = st.iter_slabs(max_bytes=res * 8)
        for _ in range(res - res // 2):  # every row of the tiles themselves, all verified
            next(slabs)
        path = st.path(0)
        b = bytearray(path.read_bytes())
        b[-3] ^= 0x01
        path.write_bytes(bytes(b))
        with pytest.raises(CorruptTile):
            next(slabs)
        assert st.missing() == [st.tiles[0]]


# ------------------------------------------------------------------------------ the command

SMALL = ["--t-max", "8", "--dt", "0.02", "--device", "cpu", "--tile", "4", "--quiet"]


def _run(tmp_path, name, *args):
    (tmp_path / name).mkdir(exist_ok=True)
    prefix = tmp_path / name / "m"
    assert flipmap_entry([*SMALL, *args, "--out", str(prefix)]) == 0
    return prefix, json.loads(Path(f"{prefix}.json").read_text())


def _tile_count(prefix):
    return len(list((Path(f"{prefix}.tiles") / "tiles").glob("*.tile")))


@pytest.mark.parametrize("kind, res, extra", [
    ("flip", 13, ["--pyramid", "on", "--figure"]), ("flip", 12, ["--render", "bands"]), ("ftle", 13, []),
    ("horizon", 12, ["--model", "point", "--t-max", "40"]), ("energy", 13, []), ("trust", 12, []),
])
def test_the_command_writes_the_full_maps_bytes(kind, res, extra, tmp_path):
    args = ["--res", str(res), "--map", kind, *extra]
    half, meta = _run(tmp_path, "half", *args)
    full, meta_full = _run(tmp_path, "full", *args, "--no-symmetry")
    got, want = _files(half), _files(full)
    assert set(got) == set(want) and "m.npy" in got
    assert {k: v for k, v in got.items() if k != "m.json"} == {k: v for k, v in want.items() if k != "m.json"}
    sym = meta["symmetry"]
    computed = (res // 2 + res % 2) * res
    assert sym["mirrored"] and sym["pixels_computed"] == computed and sym["pixels_mirrored"] == res * res - computed
    assert meta_full["symmetry"] == {"mirrored": False, "why_not": "--no-symmetry"}
    assert meta["status_counts"] == meta_full["status_counts"]
    assert meta["pendulum_steps"] == sym["pendulum_steps_integrated"] < meta_full["pendulum_steps"]
    assert sym["pendulum_steps_covered"] == meta_full["pendulum_steps"]
    # the work folder holds only computed tiles
    assert _tile_count(half) == meta["tiles"]["n_tiles"] == len(mirror_tiles(res, 4))
    assert _tile_count(full) == len(tiles(res, 4))


@pytest.mark.parametrize("res", [13, 12])
def test_a_killed_mirrored_run_resumes_to_the_same_bytes(res, tmp_path, capsys):
    """A kill leaves some tiles saved, one cut short as a temporary and no outputs; the
    rerun computes the rest and writes the full map's bytes."""
    full, _ = _run(tmp_path, "full", "--res", str(res), "--no-symmetry")
    prefix, _ = _run(tmp_path, "half", "--res", str(res))
    n = _tile_count(prefix)
    tile_dir = Path(f"{prefix}.tiles") / "tiles"
    for p in sorted(tile_dir.glob("*.tile"))[1::2]:
        p.unlink()
    (tile_dir / ".000001.tile.dpw-tile-1-0123abcd.tmp").write_bytes(b"cut short")
    for p in Path(prefix).parent.iterdir():
        if p.is_file():
            p.unlink()
    left = _tile_count(prefix)
    capsys.readouterr()
    assert flipmap_entry([*SMALL[:-1], "--res", str(res), "--out", str(prefix)]) == 0
    err = capsys.readouterr().err
    assert f"resuming, {left} of {n} tiles already done" in err and f"{n - left} of {n} tiles computed now" in err
    assert "mirrored" in err
    got, want = _files(prefix), _files(full)
    assert {k: v for k, v in got.items() if k != "m.json"} == {k: v for k, v in want.items() if k != "m.json"}
    assert sorted(p.name for p in tile_dir.iterdir()) == [f"{i:06d}.tile" for i in range(n)]


def test_a_folder_of_the_unmirrored_run_is_resumed_unmirrored(tmp_path, capsys):
    full, _ = _run(tmp_path, "full", "--res", "12", "--no-symmetry")
    prefix, _ = _run(tmp_path, "half", "--res", "12", "--no-symmetry")
    for p in sorted((Path(f"{prefix}.tiles") / "tiles").glob("*.tile"))[:3]:
        p.unlink()
    capsys.readouterr()
    assert flipmap_entry([*SMALL[:-1], "--res", "12", "--out", str(prefix)]) == 0
    err = capsys.readouterr().err
    assert "computed without the mirror: resuming it so" in err and "3 of 9 tiles computed now" in err
    meta = json.loads(Path(f"{prefix}.json").read_text())
    assert not meta["symmetry"]["mirrored"] and "unmirrored" in meta["symmetry"]["why_not"]
    assert _files(prefix)["m.npy"] == _files(full)["m.npy"]


def test_no_symmetry_on_a_mirrored_folder_is_one_error_line_until_forced(tmp_path, capsys):
    prefix, _ = _run(tmp_path, "a", "--res", "12")
    capsys.readouterr()
    assert flipmap_entry([*SMALL, "--res", "12", "--no-symmetry", "--out", str(prefix)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--out" in err and "symmetry" in err and "--force" in err
    _, meta = _run(tmp_path, "a", "--res", "12", "--no-symmetry", "--force")
    assert not meta["symmetry"]["mirrored"] and _tile_count(prefix) == 9


@pytest.mark.parametrize("extra, why", [(["--omega1", "0.5"], "velocities"), (["--center", "0.2,0", "--span", "2.5"], "centred"),
                                        (["--map", "horizon", "--twin-offset", "plus"], "twin-offset plus")])
def test_the_command_integrates_every_pixel_where_the_map_is_not_symmetric(extra, why, tmp_path):
    prefix, meta = _run(tmp_path, "a", "--res", "12", *extra)
    assert not meta["symmetry"]["mirrored"] and why in meta["symmetry"]["why_not"]
    assert _tile_count(prefix) == 9 and meta["tiles"]["n_tiles"] == 9


def test_the_bench_row_times_the_main_job_whole_and_mirrored(tmp_path):
    r = subprocess.run([sys.executable, "-m", "dpwarp", "bench", "--suite", "symmetry", "--quick", "--device", "cpu",
                        "--repeats", "1", "--out", str(tmp_path / "s")], cwd=tmp_path, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads((tmp_path / "s.json").read_text())
    (row,) = rep["symmetry"]
    assert row["same_map"] and row["covered_steps_match"] and row["model"] == "rod" and row["precision"] == "float64"
    assert row["mirrored"]["pendulum_steps"] < row["full"]["pendulum_steps"] == row["covered_steps"]
    for k in ("full", "mirrored"):
        assert np.isfinite(row[k]["steps_per_s"]) and row[k]["steps_per_s"] > 0
    assert row["speedup"] > 0 and row["speedup_of_fastest"] > 0 and any(line.startswith("symmetry cpu") for line in r.stdout.splitlines())
