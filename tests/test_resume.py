"""flipmap resumes after SIGKILL, refuses other parameters, and recomputes damaged tiles.

The runs mirror their top half (the default); the reference is the map integrated on every
pixel (``--no-symmetry``), so every resumed run is also checked to give its bytes."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from dpwarp.cli.flipmap import entry

ROOT = Path(__file__).resolve().parents[1]
# 36 tiles of 16², 18 of them computed (the top half), that take a few tens of ms each on one core:
# long enough to be killed midway
RUN = ["--res", "96", "--tile", "16", "--t-max", "100", "--dt", "0.01", "--device", "cpu", "--quiet"]
N = 18
OUTPUTS = (".npy", ".png")


def flipmap(*args, **kw):
    return subprocess.Popen([sys.executable, str(ROOT / "scripts" / "flipmap.py"), *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def tile_files(prefix):
    d = Path(str(prefix) + ".tiles") / "tiles"
    return [p for p in d.iterdir() if p.name.endswith(".tile")] if d.is_dir() else []


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    d = tmp_path_factory.mktemp("ref")
    assert entry([*RUN, "--out", str(d / "m"), "--no-symmetry"]) == 0
    return {ext: (d / ("m" + ext)).read_bytes() for ext in OUTPUTS}


def same_outputs(prefix, ref):
    for ext in OUTPUTS:
        assert Path(str(prefix) + ext).read_bytes() == ref[ext], ext


def kill_after(prefix, n_tiles, timeout=120):
    """Start flipmap, SIGKILL it as soon as ``n_tiles`` tiles are on disk; return how many were."""
    p = flipmap(*RUN, "--out", str(prefix))
    t0 = time.monotonic()
    try:
        while len(tile_files(prefix)) < n_tiles:
            assert p.poll() is None, f"finished before the kill: {p.stderr.read()}"
            assert time.monotonic() - t0 < timeout
            time.sleep(0.005)
        p.send_signal(signal.SIGKILL)
    finally:
        p.wait()
    assert p.returncode == -signal.SIGKILL
    return len(tile_files(prefix))


def test_kill_then_rerun_computes_only_missing_tiles(tmp_path, uninterrupted):
    out = tmp_path / "m"
    k = kill_after(out, 4)
    assert 4 <= k < N
    assert not any(Path(str(out) + ext).exists() for ext in OUTPUTS + (".json",))
    # second kill, then finish
    k2 = kill_after(out, k + 3)
    assert k2 < N
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "flipmap.py"), *RUN[:-1], "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert f"resuming, {k2} of {N} tiles already done" in r.stderr
    assert f"{N - k2} of {N} tiles computed now" in r.stderr
    same_outputs(out, uninterrupted)


ASSEMBLE_AND_HANG = textwrap.dedent("""
    import os, sys, time
    from pathlib import Path
    import dpwarp.pyramid as pyramid
    real = pyramid.PngStreamWriter.write_rows
    n = [0]
    def write_rows(self, rows):
        real(self, rows)
        n[0] += 1
        if n[0] == 3:  # well inside the assembly: tell the test, then wait for SIGKILL
            Path(sys.argv[1]).write_text("inside")
            time.sleep(300)
    pyramid.PngStreamWriter.write_rows = write_rows
    pyramid.PngStreamWriter.ROWS_PER_BATCH = 1
    from dpwarp.cli.flipmap import entry
    sys.exit(entry(sys.argv[2:]))
""")


def test_kill_during_assembly_leaves_no_partial_output(tmp_path, uninterrupted):
    """SIGKILL while the final files are being written: no partial file under a final name;
    the rerun finishes them with the right bytes."""
    out = tmp_path / "m"
    assert entry([*RUN, "--out", str(out)]) == 0
    for ext in OUTPUTS:  # make the earlier outputs recognisably different
        Path(str(out) + ext).write_bytes(b"old")
    marker = tmp_path / "inside"
    p = subprocess.Popen([sys.executable, "-c", ASSEMBLE_AND_HANG, str(marker), *RUN, "--out", str(out)],
                         stderr=subprocess.PIPE, text=True)
    try:
        t0 = time.monotonic()
        while not marker.exists():
            assert p.poll() is None, p.stderr.read()
            assert time.monotonic() - t0 < 120
            time.sleep(0.01)
        p.send_signal(signal.SIGKILL)
    finally:
        p.wait()
    for ext in OUTPUTS:
        assert Path(str(out) + ext).read_bytes() == b"old"
    assert any(q.name.startswith(".m.") for q in tmp_path.iterdir())  # the killed run's temporaries
    assert entry([*RUN, "--out", str(out)]) == 0
    same_outputs(out, uninterrupted)
    assert not any(q.name.startswith(".") for q in tmp_path.iterdir())


def test_killed_at_many_moments_still_ends_with_the_same_bytes(tmp_path, uninterrupted):
    """SIGKILL at a spread of moments (start-up, computing, assembling), rerunning each
    time, until a run completes: the outputs are those of an uninterrupted run."""
    out = tmp_path / "m"
    for delay in (0.05, 0.3, 0.6, 0.8, 0.9, 1.0, 1.1, 1.2, 1.4, 1.7, 2.0, 2.5, 3.0, None):
        p = flipmap(*RUN, "--out", str(out))
        try:
            p.wait(timeout=delay)
        except subprocess.TimeoutExpired:
            p.send_signal(signal.SIGKILL)
        p.wait()
        if p.returncode == 0:
            break
        assert p.returncode == -signal.SIGKILL, p.stderr.read()
    assert p.returncode == 0
    same_outputs(out, uninterrupted)


def test_other_parameters_refused_then_forced(tmp_path, capsys, uninterrupted):
    out = tmp_path / "m"
    other = [a if a != "100" else "90" for a in RUN]  # --t-max 90
    assert entry([*other, "--out", str(out)]) == 0
    before = sorted(p.name for p in tmp_path.iterdir())
    capsys.readouterr()
    assert entry([*RUN, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--out" in err and "t_max" in err and "--force" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    assert entry([*RUN, "--out", str(out), "--force"]) == 0
    same_outputs(out, uninterrupted)


def test_other_tile_size_refused(tmp_path, capsys):
    out = tmp_path / "m"
    assert entry([*RUN, "--out", str(out)]) == 0
    capsys.readouterr()
    assert entry([*[a if a != "16" else "32" for a in RUN], "--out", str(out)]) == 2
    assert "--tile" in capsys.readouterr().err


def test_rerender_reuses_every_tile(tmp_path, capsys):
    out = tmp_path / "m"
    assert entry([*RUN, "--out", str(out)]) == 0
    npy = Path(str(out) + ".npy").read_bytes()
    assert entry([*RUN[:-1], "--out", str(out), "--render", "bands"]) == 0
    assert f"0 of {N} tiles computed now" in capsys.readouterr().err
    assert Path(str(out) + ".npy").read_bytes() == npy


@pytest.mark.parametrize("damage", ["flip", "truncate"])
def test_damaged_tile_is_recomputed(tmp_path, capsys, uninterrupted, damage):
    out = tmp_path / "m"
    assert entry([*RUN, "--out", str(out)]) == 0
    victim = sorted(tile_files(out))[10]
    b = bytearray(victim.read_bytes())
    if damage == "flip":
        b[-100] ^= 0x01  # one bit of the payload: only the checksum notices
    else:
        b = b[: len(b) // 2]
    victim.write_bytes(bytes(b))
    for ext in OUTPUTS:
        Path(str(out) + ext).unlink()
    capsys.readouterr()
    assert entry([*RUN[:-1], "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "damaged" in err and f"1 of {N} tiles computed now" in err
    same_outputs(out, uninterrupted)


def test_second_run_into_a_busy_folder_is_refused(tmp_path, capsys):
    from dpwarp.tilestore import TileStore

    out = tmp_path / "m"
    assert entry([*RUN, "--out", str(out)]) == 0
    import json

    key = json.loads((tmp_path / "m.tiles" / "manifest.json").read_text())["key"]
    with TileStore.open(tmp_path / "m.tiles", key, 96, mirror=True):
        capsys.readouterr()
        assert entry([*RUN, "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "in use" in err


def test_discard_tiles(tmp_path, uninterrupted):
    out = tmp_path / "m"
    assert entry([*RUN, "--out", str(out), "--discard-tiles"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.json", "m.npy", "m.png"]
    same_outputs(out, uninterrupted)
