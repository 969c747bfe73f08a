"""The public Python API as a notebook user meets it: names importable from ``dpwarp``,
RGB images, results that show themselves, the labelled figure of one map (also written
by ``flipmap --figure``), and the progress and first-run messages of the commands."""

import re
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

import dpwarp
from dpwarp import progress
from dpwarp.cli.flipmap import entry as flipmap

ROOT = Path(__file__).resolve().parents[1]
SMALL = ["--res", "24", "--tile", "8", "--t-max", "12", "--dt", "0.05", "--device", "cpu"]


def test_public_names():
    from dpwarp import (INTEGRATORS, MODELS, MapOptions, MapResult, ParamError, RunParams, compute_flip_map,  # noqa: F401
                        compute_map, derivatives, energies, integrate)

    assert "rk4" in INTEGRATORS and "rod" in MODELS
    assert set(dpwarp.__all__) <= set(dir(dpwarp))
    with pytest.raises(AttributeError):
        dpwarp.no_such_name  # noqa: B018
    version = re.search(r'(?m)^version = "([^"]+)"', (ROOT / "pyproject.toml").read_text()).group(1)
    assert dpwarp.__version__ == version


@pytest.fixture(scope="module")
def flip():
    return dpwarp.compute_flip_map(dpwarp.RunParams(res=32, t_max=30.0, dt=0.02), device="cpu")


def test_images_are_rgb(flip):
    from dpwarp.render import WIKIPEDIA_BANDS, flip_bands_image

    assert flip.kind == "flip"
    bands = flip.image(render="bands")
    assert bands.shape == (32, 32, 3) and bands.dtype == np.uint8
    assert np.array_equal(bands, flip_bands_image(flip.values)[:, :, ::-1])
    red = (flip.values > 10) & (flip.values <= 100)  # Wikipedia's red band, BGR (0, 0, 220)
    assert red.any() and WIKIPEDIA_BANDS[1][1] == (0, 0, 220)
    assert (bands[red] == (220, 0, 0)).all()
    img = flip.image()
    assert img.shape == (32, 32, 3) and (img[np.isnan(flip.values)] == 0).all()  # black: no flip


def test_result_shows_itself_as_its_figure(flip):
    png = flip._repr_png_()
    decoded = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert np.array_equal(decoded, flip.figure_bgr())
    fig = flip.figure()
    assert np.array_equal(fig, decoded[:, :, ::-1]) and fig.shape[0] > 512 and fig.shape[1] > 512
    assert "flip" in repr(flip) and "32x32" in repr(flip) and len(repr(flip)) < 200


@pytest.mark.parametrize("kind", ["ftle", "energy", "trust"])
def test_sensitivity_results_know_their_kind_and_draw(kind):
    opts = dpwarp.MapOptions(energy_scale="absolute")
    r = dpwarp.compute_map(kind, dpwarp.RunParams(model="point", res=12, t_max=5.0, dt=0.05), opts, device="cpu")
    assert r.kind == kind and r.options == opts
    assert r.image().shape == (12, 12, 3) and r.figure().ndim == 3
    with pytest.raises(ValueError, match="bands"):
        r.image(render="bands")


def test_flipmap_figure_output(tmp_path, capsys):
    for render in ("log", "bands"):
        out = tmp_path / render
        assert flipmap([*SMALL, "--quiet", "--render", render, "--figure", "--out", str(out)]) == 0
        fig = cv2.imread(str(out) + ".figure.png")
        plain = cv2.imread(str(out) + ".png")
        assert fig.shape[0] > 400 and fig.shape[1] > fig.shape[0]  # map, axes and key
        # the map is in the figure, each map pixel a block of display/res pixels
        colours = {tuple(c) for c in plain.reshape(-1, 3)}
        assert colours <= {tuple(c) for c in fig.reshape(-1, 3)}
    assert flipmap([*SMALL, "--quiet", "--map", "energy", "--figure", "--out", str(tmp_path / "e")]) == 0
    assert cv2.imread(str(tmp_path / "e.figure.png")) is not None
    (tmp_path / "x.figure.png").mkdir()  # in the way: refused before any work
    assert flipmap([*SMALL, "--quiet", "--figure", "--out", str(tmp_path / "x")]) == 2
    assert not (tmp_path / "x.npy").exists()


def test_preview_is_a_strided_subsample(tmp_path):
    from dpwarp.tiled_run import TiledRun
    from dpwarp.flipmap import FlipTile

    p = dpwarp.RunParams(res=40, t_max=3.0, dt=0.05)
    with TiledRun(tmp_path / "m", p, {"map": "flip", "params": p.to_dict()}, FlipTile, device="cpu", tile_size=16) as run:
        run.compute()
        run.write(lambda v, s: np.zeros(v.shape + (3,), np.uint8))
        full = np.load(tmp_path / "m.npy")
        for edge in (40, 13, 7):
            v, s = run.preview(edge)
            k = -(-40 // edge)
            assert np.array_equal(v, full[::k, ::k], equal_nan=True) and s.shape == v.shape


# messages ---------------------------------------------------------------------------------


def test_eta_only_once_there_is_one(monkeypatch):
    now = [100.0]
    monkeypatch.setattr(progress.time, "perf_counter", lambda: now[0])
    bar = progress.Progress(1000, "map", enabled=False, tiles=10)
    bar._enabled, bar._t0 = True, 100.0  # count without drawing
    for done, t in ((1, 100.2), (10, 150.0), (60, 101.0)):
        bar.done, now[0] = done, t
        assert "ETA" not in bar._status()  # 0.1 % done; 1 % after 50 s; 6 % after 1 s: no ETA yet
    bar.done, now[0] = 100, 110.0
    assert "ETA 1:30" in bar._status()  # 10 % in 10 s
    bar.tiles_done, bar.pendulum_steps = 3, 5_000_000
    assert "3/10 tiles" in bar._status() and "5e+05 pendulum-steps/s" in bar._status()


def test_compile_notice_only_when_the_warm_up_is_slow():
    import time

    from dpwarp.engine import compile_notice

    said = []
    with compile_notice(said.append, after_s=0.05):
        time.sleep(0.3)
    assert said[0].startswith("compiling kernels (first run only") and said[1].startswith("kernels compiled in")
    said.clear()
    with compile_notice(said.append, after_s=5.0):
        pass
    assert said == []


def test_rerun_says_the_map_was_reused(tmp_path, capsys):
    out = tmp_path / "m"
    assert flipmap([*SMALL, "--out", str(out)]) == 0
    capsys.readouterr()
    assert flipmap([*SMALL, "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "reusing them, nothing to compute" in err and "--force" in err
    assert f"the map was reused from {out}.tiles" in err
    assert "%|" not in err and "steps/s" not in err  # no empty bar, no rate of nothing


def test_subcommands_and_python_m(tmp_path, capsys):
    import subprocess

    from dpwarp.cli import COMMANDS, main

    assert main(["--help"]) == 0
    listing = capsys.readouterr().out
    assert all(name in listing for name in COMMANDS)
    assert main(["flipmapp"]) == 2 and "did you mean 'flipmap'" in capsys.readouterr().err
    assert main([]) == 2
    r = subprocess.run([sys.executable, "-m", "dpwarp", "flipmap", "--res", "0"], capture_output=True, text=True,
                       cwd=tmp_path, timeout=120)
    assert r.returncode == 2 and r.stderr.startswith("dpwarp flipmap: error: --res") and len(r.stderr.splitlines()) == 1
