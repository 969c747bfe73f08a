"""Flip volumes of the triple pendulum: each slice is the plane's flip map, the volume is point
symmetric, resumes from its slices, and the command's outputs and errors behave."""

import json
import subprocess
import sys

import numpy as np
import pytest

from dpwarp.flipmap import compute_flip_map
from dpwarp.params import ParamError, RunParams
from dpwarp.volume import VolumeSpec

RUN = ["--res", "12", "--t-max", "4", "--device", "cpu", "--quiet"]


def volume(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "dpwarp", "volume", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=600)


def test_volume_slices_are_flip_maps_and_the_volume_is_point_symmetric(tmp_path):
    out = tmp_path / "v"
    r = volume(*RUN, "--m", "1,0.8,0.6", "--out", str(out))
    assert r.returncode == 0, r.stderr
    v = np.load(f"{out}.npy")
    s = np.load(f"{out}.status.npy")
    meta = json.loads(open(f"{out}.json").read())
    assert v.shape == (12, 12, 12) and v.dtype == np.float64 and s.dtype == np.int8
    assert meta["shape"] == [12, 12, 12] and len(meta["slice_angles"]) == 12
    # (θ1, θ2, θ3) → (−θ1, −θ2, −θ3) at rest: the volume is point symmetric, bit for bit
    assert np.array_equal(np.nan_to_num(v, nan=-1), np.nan_to_num(v[::-1, ::-1, ::-1], nan=-1))
    assert np.array_equal(s, s[::-1, ::-1, ::-1])
    # slice 3 is the flip map of the plane at its θ3
    p = RunParams(model="triple", masses=(1.0, 0.8, 0.6), res=12, t_max=4.0, fixed=(meta["slice_angles"][3],))
    m = compute_flip_map(p, device="cpu", progress=False)
    assert np.array_equal(np.nan_to_num(m.values, nan=-1), np.nan_to_num(v[3], nan=-1))
    assert np.array_equal(m.status.astype(np.int8), s[3])
    # a rerun reuses every slice and writes the same bytes
    before = open(f"{out}.npy", "rb").read()
    r = volume(*RUN, "--m", "1,0.8,0.6", "--out", str(out))
    assert r.returncode == 0, r.stderr
    meta = json.loads(open(f"{out}.json").read())
    assert meta["slices"]["reused"] == 6 and meta["slices"]["mirrored"] == 6
    assert open(f"{out}.npy", "rb").read() == before
    # the mirrored half is bitwise what integrating it gives
    full = tmp_path / "full"
    r = volume(*RUN, "--m", "1,0.8,0.6", "--out", str(full), "--no-symmetry")
    assert r.returncode == 0, r.stderr
    assert open(f"{full}.npy", "rb").read() == before
    assert open(f"{full}.status.npy", "rb").read() == open(f"{out}.status.npy", "rb").read()
    assert json.loads(open(f"{full}.json").read())["slices"]["computed_this_run"] == 12


def test_slices_integrated_as_slabs_are_the_slices_integrated_alone(tmp_path):
    """--slab K integrates K slices as one tile job (what CUDA does by default): the volume is
    byte for byte the one of slices integrated alone, and the slabs' slice folders resume
    either way (slices already done are reused, the others grouped)."""
    args = ("--res", "10", "--t-max", "3", "--device", "cpu", "--quiet", "--no-symmetry", "--depth", "0.4,2")
    alone = tmp_path / "alone"
    r = volume(*args, "--slab", "1", "--out", str(alone))
    assert r.returncode == 0, r.stderr
    slab = tmp_path / "slab"
    r = volume(*args, "--slab", "4", "--out", str(slab))
    assert r.returncode == 0, r.stderr
    meta = json.loads(open(f"{slab}.json").read())
    assert meta["slab_slices"] == 4 and meta["slices"]["computed_this_run"] == 10
    for suffix in (".npy", ".status.npy"):
        assert open(f"{slab}{suffix}", "rb").read() == open(f"{alone}{suffix}", "rb").read()
    # drop three slices' folders: a rerun in slabs recomputes just those, into the same bytes
    import shutil
    for k in (0, 5, 6):
        shutil.rmtree(f"{slab}.slices/{k:04d}.tiles")
    r = volume(*args, "--slab", "3", "--out", str(slab))
    assert r.returncode == 0, r.stderr
    meta = json.loads(open(f"{slab}.json").read())
    assert meta["slices"]["computed_this_run"] == 3 and meta["slices"]["reused"] == 7
    for suffix in (".npy", ".status.npy"):
        assert open(f"{slab}{suffix}", "rb").read() == open(f"{alone}{suffix}", "rb").read()


def test_an_off_centre_volume_is_not_mirrored(tmp_path):
    out = tmp_path / "v"
    r = volume("--res", "6", "--t-max", "2", "--device", "cpu", "--quiet", "--depth", "0.5,2", "--out", str(out))
    assert r.returncode == 0, r.stderr
    meta = json.loads(open(f"{out}.json").read())
    assert meta["symmetry"]["mirrored_slices"] == 0 and "centred" in meta["symmetry"]["why_not"]
    assert meta["slices"]["computed_this_run"] == 6


@pytest.mark.parametrize("args, option", [
    (["--system", "point"], "--system"),
    (["--axis", "1"], "--axis"),
    (["--depth", "0,3.5"], "--depth"),
    (["--gallery", "0"], "--gallery"),
    (["--slab", "0"], "--slab"),
])
def test_bad_volume_options_get_one_line(tmp_path, args, option):
    r = volume(*RUN, *args, "--out", str(tmp_path / "v"))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and option in r.stderr, r.stderr
    assert not list(tmp_path.glob("v*"))


def test_volume_spec_checks_its_axis():
    p = RunParams(model="triple", res=4, t_max=1.0, plane=(1, 3))
    assert VolumeSpec(p, 2).others == [2]
    with pytest.raises(ParamError):
        VolumeSpec(p, 3)


def test_volume_video_sweeps_the_slices(tmp_path):
    pytest.importorskip("av")
    from dpwarp.videofile import probe

    out = tmp_path / "v"
    r = volume("--res", "8", "--t-max", "2", "--device", "cpu", "--quiet", "--video", "--video-size", "64",
               "--out", str(out))
    assert r.returncode == 0, r.stderr
    info, frames = probe(f"{out}.mp4", keep=(0, 7))
    assert info.frames == 8 and (info.width, info.height) == (64, 88)
    # the first and last slices are 180° turns of each other, and so are their frames' maps
    a, b = frames[0][24:].astype(int), frames[7][24:, ::-1][::-1].astype(int)
    assert np.abs(a - b).mean() < 6  # (lossy H.264)
    r = volume("--res", "8", "--t-max", "2", "--device", "cpu", "--quiet", "--video", "--video-size", "63",
               "--out", str(tmp_path / "w"))
    assert r.returncode == 2 and "--video-size" in r.stderr
