"""scripts/flipmap.py end to end: files, image shape, metadata, and every kind of bad input."""

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from dpwarp.cli.flipmap import entry

ROOT = Path(__file__).resolve().parents[1]
SMALL = ["--res", "16", "--t-max", "5", "--dt", "0.02", "--quiet"]


def run_script(*args, cwd=None):
    return subprocess.run([sys.executable, str(ROOT / "scripts" / "flipmap.py"), *args],
                          capture_output=True, text=True, cwd=cwd, timeout=300)


def test_end_to_end(tmp_path):
    out = tmp_path / "map"
    r = run_script("--res", "20", "--t-max", "6", "--dt", "0.02", "--device", "cpu", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "cpu" in r.stderr and "%" in r.stderr  # says the device, shows progress
    img = cv2.imread(str(out) + ".png", cv2.IMREAD_UNCHANGED)
    assert img.shape == (20, 20, 3) and img.dtype == np.uint8
    t = np.load(str(out) + ".npy")
    assert t.shape == (20, 20) and t.dtype == np.float64
    assert np.isnan(t).any() and np.isfinite(t).any() and np.nanmax(t) <= 6.0
    meta = json.loads(Path(str(out) + ".json").read_text())
    assert meta["params"]["res"] == 20 and meta["params"]["model"] == "rod" and meta["params"]["t_max"] == 6.0
    assert meta["time_unit"] == "sqrt(l1/g)" and meta["dtype"] == "float64" and meta["device"].startswith("cpu")
    assert meta["pendulum_steps"] > 0 and meta["pendulum_steps_per_s"] > 0 and meta["elapsed_s"] > 0
    assert meta["dpwarp_version"] and meta["warp_version"]
    assert sum(meta["status_counts"].values()) == 400
    assert meta["status_counts"]["flipped"] == int(np.isfinite(t).sum())
    # never-flipping starts get the never colour (black in log mode)
    assert (img[np.isnan(t)] == 0).all()
    # plus the work folder of finished tiles (resume, re-render): docs/scale.md
    assert sorted(p.name for p in tmp_path.iterdir()) == ["map.json", "map.npy", "map.png", "map.tiles"]


def test_bands_render_and_reproducibility(tmp_path):
    args = [*SMALL, "--model", "point", "--m2", "2", "--render", "bands", "--precision", "float32"]
    assert entry([*args, "--out", str(tmp_path / "a")]) == 0
    assert entry([*args, "--out", str(tmp_path / "b")]) == 0
    assert (tmp_path / "a.png").read_bytes() == (tmp_path / "b.png").read_bytes()
    np.testing.assert_array_equal(np.load(tmp_path / "a.npy"), np.load(tmp_path / "b.npy"))
    img = cv2.imread(str(tmp_path / "a.png"))
    t = np.load(tmp_path / "a.npy")
    assert (img[np.isnan(t)] == 255).all()  # white: never flips
    assert (img[np.isfinite(t)] == (0, 200, 0)).all()  # all flips within t_max = 5 < 10: green
    meta = json.loads((tmp_path / "a.json").read_text())
    assert meta["params"]["m2"] == 2.0 and meta["dtype"] == "float32" and meta["render"]["mode"] == "bands"


BAD = [
    (["--res", "0"], "--res"),
    (["--res", "-3"], "--res"),
    (["--res", "1000000000"], "--res"),
    (["--res", "abc"], "--res"),
    (["--dt", "0"], "--dt"),
    (["--dt", "-0.1"], "--dt"),
    (["--dt", "nan"], "--dt"),
    (["--t-max", "0"], "--t-max"),
    (["--t-max", "-5"], "--t-max"),
    (["--t-max", "inf"], "--t-max"),
    (["--m1", "nan"], "--m1"),
    (["--l2", "0"], "--l2"),
    (["--system", "quadruple"], "--system"),
    (["--system", "triple", "--m", "1,2"], "--m"),
    (["--system", "triple", "--plane", "1,1"], "--plane"),
    (["--system", "point", "--plane", "1,3"], "--plane"),
    (["--integrator", "euler9"], "--integrator"),
    (["--precision", "half"], "--precision"),
    (["--device", "tpu"], "--device"),
    (["--device", "cuda:7"], "--device"),
    (["--span", "3.2"], "--span"),
    (["--center", "1,0", "--span", "2.5"], "--span"),
    (["--never-color", "#12"], "--never-color"),
    (["--never-color", ""], "--never-color"),
    (["--device", " "], "--device"),
    (["--tile", "0"], "--tile"),
    (["--dt", "1e-300"], "--dt"),
    (["--res", "131072", "--tile", "1"], "--tile"),  # 1.7e10 tiles: refused with the memory they would need
    (["--workers", "0"], "--workers"),
    (["--scale", "2,1"], "--scale"),
    (["--scale", "1,1"], "--scale"),
    (["--scale", "nan,2"], "--scale"),
    (["--scale", "1,inf"], "--scale"),
    (["--scale", "0,2"], "--scale"),
    (["--scale=-1,2"], "--scale"),
    (["--scale", "1e-9,5"], "--scale"),  # below what the flip image draws: t_max/1e6
    (["--scale", "1"], "--scale"),
    (["--scale", "a,b"], "--scale"),
    (["--scale", "0.1,2", "--render", "bands"], "--scale"),
    (["--map", "energy", "--scale", "0,1e-3"], "--scale"),
    (["--map", "horizon", "--scale=-1,2"], "--scale"),
    (["--map", "trust", "--scale", "0.1,2"], "--scale"),
]


@pytest.mark.parametrize("args, option", BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_input_is_one_line_exit_2_no_files(args, option, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        sys.exit(entry([*SMALL, *args, "--out", str(tmp_path / "x")]))
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and option in err and "error" in err, err
    assert len(err) < 300, err  # no 300-digit numbers
    assert list(tmp_path.iterdir()) == []


def test_a_fixed_scale_colours_the_map_as_given_and_is_recorded(tmp_path):
    """--scale LO,HI: the same values, the PNG exactly the kind's image on that scale; without it the
    scale recorded is the one fitted to the map's values."""
    from dpwarp.maps import ColorScale, map_image

    assert entry([*SMALL, "--device", "cpu", "--out", str(tmp_path / "fit")]) == 0
    assert entry([*SMALL, "--device", "cpu", "--scale", "0.5,3", "--out", str(tmp_path / "fixed")]) == 0
    v = np.load(tmp_path / "fixed.npy")
    np.testing.assert_array_equal(v, np.load(tmp_path / "fit.npy"))
    assert np.isfinite(v).any() and np.nanmax(v) > 3 and np.nanmin(v) < 3  # values on both sides of HI
    img = cv2.imread(str(tmp_path / "fixed.png"))
    want = map_image("flip", v, np.zeros(v.shape, np.int32), ColorScale(0.5, 3.0, True, "viridis"))
    np.testing.assert_array_equal(img, want)
    assert not np.array_equal(img, cv2.imread(str(tmp_path / "fit.png")))
    fixed = json.loads((tmp_path / "fixed.json").read_text())["render"]["scale"]
    assert fixed == {"lo": 0.5, "hi": 3.0, "log": True, "fixed": True}
    fit = json.loads((tmp_path / "fit.json").read_text())["render"]["scale"]
    assert fit == {"lo": float(np.nanmin(v)), "hi": 5.0, "log": True, "fixed": False}

    # a sensitivity map: linear, and a negative LO written --scale=LO,HI
    assert entry([*SMALL, "--device", "cpu", "--map", "ftle", "--scale=-0.5,2", "--out", str(tmp_path / "f")]) == 0
    v = np.load(tmp_path / "f.npy")
    st = np.load(tmp_path / "f.status.npy")
    want = map_image("ftle", v, st, ColorScale(-0.5, 2.0, False, "inferno"))
    np.testing.assert_array_equal(cv2.imread(str(tmp_path / "f.png")), want)
    render = json.loads((tmp_path / "f.json").read_text())["render"]
    assert (render["lo"], render["hi"], render["log"], render["fixed"]) == (-0.5, 2.0, False, True)


def test_an_empty_device_means_auto_as_in_explore_and_the_api(tmp_path, capsys):
    from dpwarp import devices

    assert entry([*SMALL, "--device", "", "--out", str(tmp_path / "x")]) == 0
    meta = json.loads((tmp_path / "x.json").read_text())
    assert meta["device"] == devices.describe(devices.resolve("auto")[0]) == devices.describe(devices.resolve("")[0])


def test_bad_input_sensitivity_map_and_out(tmp_path, capsys):
    for args, option in ((["--map", "ftle", "--never-color", ""], "--never-color"),
                         (["--out", str(tmp_path / "sub") + "/"], "--out"),
                         (["--out", str(tmp_path) + "/"], "--out")):
        with pytest.raises(SystemExit) as e:
            sys.exit(entry([*SMALL, *args] + ([] if "--out" in args else ["--out", str(tmp_path / "x")])))
        err = capsys.readouterr().err.strip()
        assert e.value.code == 2 and len(err.splitlines()) == 1 and option in err, err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("where", ["missing/dir/x", "afile/x"])
def test_unwritable_output_is_refused_before_computing(where, tmp_path, capsys):
    (tmp_path / "afile").write_text("not a folder")
    before = sorted(tmp_path.iterdir())
    assert entry([*SMALL, "--out", str(tmp_path / where)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--out" in err
    assert sorted(tmp_path.iterdir()) == before


def test_script_reports_bad_input_without_traceback(tmp_path):
    r = run_script(*SMALL, "--dt", "-1", "--out", str(tmp_path / "x"), cwd=tmp_path)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [r.stderr.strip()] and "Traceback" not in r.stderr
    assert list(tmp_path.iterdir()) == []


def test_help_explains_units():
    r = run_script("--help")
    assert r.returncode == 0
    for word in ("rad", "√(l1/g)", "--t-max", "--integrator", "--render"):
        assert word in r.stdout


def test_failed_write_leaves_no_file(tmp_path, monkeypatch):
    """A failure while writing (here: the PNG encoder) leaves none of the three files
    (only the finished tiles, kept for a rerun)."""
    import dpwarp.output as output
    import dpwarp.pyramid as pyramid

    def boom(self):
        raise output.OutputError("simulated encoder failure")

    monkeypatch.setattr(pyramid.PngStreamWriter, "close", boom)
    assert entry([*SMALL, "--out", str(tmp_path / "x")]) == 2
    assert [p.name for p in tmp_path.iterdir()] == ["x.tiles"]  # not even a temporary file
