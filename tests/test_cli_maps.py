"""``flipmap --map ftle|horizon|energy|trust`` and ``atlas`` end to end, and every kind of
bad input to their new options: one error line naming the option, exit 2, no files."""

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from dpwarp.cli.atlas import entry as atlas_entry
from dpwarp.cli.flipmap import entry as flipmap_entry
from dpwarp.maps import MAP_KINDS, ColorScale, MapOptions, compute_map, map_image
from dpwarp.params import RunParams

ROOT = Path(__file__).resolve().parents[1]
# the CLI runs on one device: the first of DPWARP_TEST_DEVICES (see conftest.py), else the CPU
DEV = (os.environ.get("DPWARP_TEST_DEVICES") or "cpu").split(",")[0]
SMALL = ["--res", "12", "--t-max", "8", "--dt", "0.02", "--quiet", "--device", DEV]


@pytest.mark.parametrize("kind", ["ftle", "horizon", "energy", "trust"])
def test_flipmap_writes_each_sensitivity_map(kind, tmp_path):
    out = tmp_path / kind
    extra = ["--t-max", "40", "--model", "point"] if kind == "horizon" else []
    assert flipmap_entry([*SMALL, *extra, "--map", kind, "--out", str(out)]) == 0
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == [f"{kind}.json", f"{kind}.npy", f"{kind}.png", f"{kind}.status.npy", f"{kind}.tiles"]
    values = np.load(f"{out}.npy")
    status = np.load(f"{out}.status.npy")
    meta = json.loads(Path(f"{out}.json").read_text())
    assert values.shape == status.shape == (12, 12) and values.dtype == np.float64
    # the files hold the real map: recompute it directly
    p = RunParams(**meta["params"])
    r = compute_map(kind, p, MapOptions(**meta["options"]), DEV)
    np.testing.assert_array_equal(values, r.values)
    np.testing.assert_array_equal(status, r.status)
    assert meta["map"] == kind and meta["map_units"] == MAP_KINDS[kind].units(p, MapOptions(**meta["options"]))
    assert sum(meta["status_counts"].values()) == 144 and meta["symmetry"]["mirrored"]
    # half the pixels integrated (the map's steps there), the rest mirrored
    assert meta["pendulum_steps"] == meta["symmetry"]["pendulum_steps_integrated"] < r.pendulum_steps
    assert meta["symmetry"]["pendulum_steps_covered"] == r.pendulum_steps
    # the PNG is the map, one pixel per start, coloured with the recorded scale
    img = cv2.imread(f"{out}.png")
    sc = ColorScale(**{k: meta["render"][k] for k in ("lo", "hi", "log", "colormap")})
    np.testing.assert_array_equal(img, map_image(kind, values, status, sc))
    if kind == "horizon":
        assert np.isfinite(values).any() and np.isnan(values).any()


def test_flip_map_is_unchanged_by_the_map_options(tmp_path):
    assert flipmap_entry([*SMALL, "--out", str(tmp_path / "a")]) == 0
    assert flipmap_entry([*SMALL, "--map", "flip", "--delta0", "1e-6", "--renorm", "3", "--out", str(tmp_path / "b")]) == 0
    assert (tmp_path / "a.png").read_bytes() == (tmp_path / "b.png").read_bytes()
    assert json.loads((tmp_path / "a.json").read_text())["render"]["colormap"] == "viridis"


FLIPMAP_BAD = [
    (["--map", "spectrum"], "--map"),
    (["--map", "lyapunov", "--renorm", "0"], "--renorm"),
    (["--map", "lyapunov", "--renorm", "100000"], "--renorm"),  # would overflow between QRs
    (["--map", "horizon", "--delta0", "-1e-9"], "--delta0"),
    (["--map", "horizon", "--delta0", "0"], "--delta0"),
    (["--map", "horizon", "--delta0", "abc"], "--delta0"),
    (["--map", "horizon", "--delta0", "nan"], "--delta0"),
    (["--map", "horizon", "--delta0", "0.1", "--tol", "0.01"], "--delta0"),
    (["--map", "horizon", "--precision", "float32"], "--delta0"),  # 1e-9 rad is below float32's resolution
    (["--map", "ftle", "--ftle-method", "twin", "--precision", "float32"], "--delta0"),
    (["--map", "horizon", "--tol", "0"], "--tol"),
    (["--map", "horizon", "--tol", "3.5"], "--tol"),
    (["--map", "horizon", "--tol", "inf"], "--tol"),
    (["--map", "ftle", "--renorm", "0"], "--renorm"),
    (["--map", "ftle", "--renorm", "2.5"], "--renorm"),
    (["--map", "ftle", "--renorm", "100000"], "--renorm"),  # would overflow between renormalisations
    (["--map", "ftle", "--ftle-method", "lyap"], "--ftle-method"),
    (["--map", "horizon", "--twin-offset", "left"], "--twin-offset"),
    (["--map", "energy", "--energy-scale", "kinetic"], "--energy-scale"),
    (["--map", "trust", "--trust-on", "time"], "--trust-on"),
    (["--map", "trust", "--trust-ref", "dt4"], "--trust-ref"),
    (["--map", "trust", "--trust-ref", "fp64"], "--trust-ref"),  # needs --precision float32
    (["--map", "trust", "--trust-tol", "0"], "--trust-tol"),
    (["--map", "trust", "--trust-tol", "-1"], "--trust-tol"),
    (["--map", "flip", "--trust-tol", "nan"], "--trust-tol"),  # checked whatever the map
    (["--map", "ftle", "--render", "bands"], "--render"),
    (["--map", "energy", "--never-color", "#12"], "--never-color"),
    (["--map", "ftle", "--colormap", "jet"], "--colormap"),
    (["--map", "ftle", "--dt", "0"], "--dt"),
]


def _one_line_exit_2(call, args, option, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        sys.exit(call(args))
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and option in err and "error" in err, err
    assert "Traceback" not in err


@pytest.mark.parametrize("args, option", FLIPMAP_BAD, ids=[" ".join(a) for a, _ in FLIPMAP_BAD])
def test_flipmap_bad_map_input(args, option, tmp_path, capsys):
    _one_line_exit_2(flipmap_entry, [*SMALL, *args, "--out", str(tmp_path / "x")], option, tmp_path, capsys)
    assert list(tmp_path.iterdir()) == []


ATLAS_BAD = [
    (["--sweep", "m2/m1"], "--sweep"),
    (["--sweep", "mass=1,2"], "--sweep"),
    (["--sweep", "m2/m1="], "--sweep"),
    (["--sweep", "m2/m1=1,,2"], "--sweep"),
    (["--sweep", "m2/m1=0,1"], "--sweep"),
    (["--sweep", "m2/m1=a,b"], "--sweep"),
    (["--sweep", "model=point,triple"], "--sweep"),
    (["--sweep", "l2/l1=1,2", "--sweep", "l2=1,3"], "--sweep"),
    (["--sweep", "dt=0.01,20"], "--sweep"),  # dt > t_max in one panel
    (["--sweep", "m1=1,2,3,4,5,6,7,8,9,10,11,12", "--sweep", "m2=1,2,3,4,5,6,7,8,9,10,11,12,13"], "--sweep"),
    (["--map", "horizon", "--sweep", "precision=float64,float32"], "--sweep"),
    (["--map", "trust", "--sweep", "renorm=1,0"], "--sweep"),
    (["--map", "ftle", "--renorm", "-3"], "--renorm"),
    (["--map", "horizon", "--tol", "5"], "--tol"),
    (["--panel", "5"], "--panel"),
    (["--panel", "x"], "--panel"),
    (["--scale", "global"], "--scale"),
    (["--colormap", "jet"], "--colormap"),
    (["--map", "nope"], "--map"),
    (["--from-data", "no/such/atlas"], "--from-data"),
    (["--res", "0"], "--res"),
]


@pytest.mark.parametrize("args, option", ATLAS_BAD, ids=[" ".join(a) for a, _ in ATLAS_BAD])
def test_atlas_bad_input(args, option, tmp_path, capsys):
    _one_line_exit_2(atlas_entry, [*SMALL, *args, "--out", str(tmp_path / "x")], option, tmp_path, capsys)
    assert list(tmp_path.iterdir()) == []


@pytest.fixture(scope="module")
def saved_atlas(tmp_path_factory):
    d = tmp_path_factory.mktemp("saved")
    assert atlas_entry([*SMALL, "--map", "energy", "--sweep", "model=point,rod", "--out", str(d / "a")]) == 0
    return d / "a.atlas"


@pytest.mark.parametrize("args, option", [
    (["--sweep", "m2/m1=1,2"], "--sweep"),
    (["--res", "8"], "--res"),
    (["--map", "ftle"], "--map"),
    (["--delta0", "1e-6"], "--delta0"),
    (["--model", "point"], "--system"),  # --model: the former name of --system
])
def test_from_data_refuses_compute_options(saved_atlas, args, option, tmp_path, capsys):
    _one_line_exit_2(atlas_entry, ["--from-data", str(saved_atlas), *args, "--out", str(tmp_path / "x"), "--quiet"],
                     option, tmp_path, capsys)
    assert list(tmp_path.iterdir()) == []


def test_from_data_rejects_a_damaged_folder(saved_atlas, tmp_path, capsys):
    import shutil

    bad = tmp_path / "bad.atlas"
    shutil.copytree(saved_atlas, bad)
    (bad / "panel_001.npy").unlink()
    out = tmp_path / "out"
    _one_line_exit_2(atlas_entry, ["--from-data", str(bad), "--out", str(out), "--quiet"], "--from-data",
                     tmp_path, capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.atlas"]


@pytest.mark.parametrize("where", ["missing/dir/x", "afile/x"])
def test_atlas_unwritable_output_is_refused_before_computing(where, tmp_path, capsys):
    (tmp_path / "afile").write_text("not a folder")
    before = sorted(tmp_path.iterdir())
    assert atlas_entry([*SMALL, "--out", str(tmp_path / where)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--out" in err
    assert sorted(tmp_path.iterdir()) == before


def test_atlas_refuses_to_replace_a_foreign_folder(tmp_path, capsys):
    (tmp_path / "x.atlas").mkdir()
    (tmp_path / "x.atlas" / "notes.txt").write_text("mine")
    assert atlas_entry([*SMALL, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--out" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.atlas"]
    assert (tmp_path / "x.atlas" / "notes.txt").read_text() == "mine"


def _script(name, *args, cwd):
    return subprocess.run([sys.executable, str(ROOT / "scripts" / name), *args], capture_output=True, text=True,
                          cwd=cwd, timeout=300)


def test_scripts_end_to_end_and_bad_input(tmp_path):
    r = _script("atlas.py", *SMALL, "--map", "trust", "--sweep", "l2/l1=0.5,1", "--out", "fig", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig.atlas", "fig.png"]
    for script in ("atlas.py", "flipmap.py"):
        r = _script(script, *SMALL, "--map", "horizon", "--tol", "-1", "--out", "bad", cwd=tmp_path)
        assert r.returncode == 2 and "Traceback" not in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and "--tol" in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig.atlas", "fig.png"]


def test_help_lists_the_maps_and_units():
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "flipmap.py"), "--help"], capture_output=True, text=True)
    assert r.returncode == 0
    for word in ("--map", "ftle", "horizon", "energy", "trust", "--delta0", "--renorm", "--trust-tol", "rad"):
        assert word in r.stdout
