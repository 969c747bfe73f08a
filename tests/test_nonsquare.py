"""Maps of W × H pixels (``--res W,H``, ``RunParams(res=(W, H))``): W columns along θ1, H rows
along θ2, arrays of shape (H, W), pixel centres as in a square map.

The maps are checked against square maps: a W × H window whose pixel pitch equals a square
map's is a block of that map's rows or columns, bit for bit (every pixel starts at the same
double and is integrated alone), and a symmetric W × H window mirrored writes the bytes of
the same map with every pixel integrated.  (That square runs write what they always wrote:
test_square_reference.py.)
"""

import json
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from dpwarp import figure
from dpwarp.cli.atlas import entry as atlas_entry
from dpwarp.cli.flipmap import entry as flipmap_entry
from dpwarp.grid import axes, mirror_refusal, mirror_tiles, pixel_size, tiles
from dpwarp.maps import compute_map
from dpwarp.params import ParamError, RunParams, normalise_res, parse_res

# the CPU and the default suite's kernels (rod, rk4, float64), a few hundred steps
SMALL = ["--t-max", "6", "--dt", "0.02", "--device", "cpu", "--quiet", "--tile", "8"]
BASE = dict(t_max=6.0, dt=0.02)


# ------------------------------------------------------------------------------ parameters


def test_res_is_kept_as_n_for_a_square_and_as_w_h_otherwise():
    assert RunParams(res=12).res == RunParams(res=(12, 12)).res == RunParams(res=[12, 12]).res == 12
    p = RunParams(res=[20, 12])
    assert p.res == (20, 12) and (p.width, p.height, p.map_shape, p.pixels, p.square) == (20, 12, (12, 20), 240, False)
    q = RunParams(res=np.int64(7))
    assert (q.res, q.width, q.height, q.square) == (7, 7, 7, True) and type(q.res) is int
    # JSON: a square keeps its int (saved keys unchanged), W x H is [W, H]; from_dict reads both back
    assert p.to_dict()["res"] == [20, 12] and RunParams(res=(12, 12)).to_dict()["res"] == 12
    assert RunParams.from_dict(json.loads(json.dumps(p.to_dict()))) == p
    assert RunParams(res=(12, 12)).to_dict() == RunParams(res=12).to_dict()


@pytest.mark.parametrize("res", [0, (0, 5), (5, 0), (3, 4, 5), (4,), "12", (2.0, 3), (True, 4), None, -1,
                                 (1 << 17) + 1, (4, (1 << 17) + 1)])
def test_bad_res_is_a_param_error_naming_res(res):
    with pytest.raises(ParamError) as e:
        RunParams(res=res)
    assert e.value.argument == "res" and e.value.option == "--res"


@pytest.mark.parametrize("text, want", [("12", 12), ("720,640", (720, 640)), (" 9 , 7 ", (9, 7)), ("8,8", 8)])
def test_parse_res_reads_n_or_w_h(text, want):
    assert parse_res(text) == want == normalise_res(want)


@pytest.mark.parametrize("args", [["--res", "0,5"], ["--res", "3,4,5"], ["--res", "a"], ["--res", "5,"],
                                  ["--res", "2.5,4"], ["--res", "4,0"]], ids=lambda a: a[1])
def test_bad_res_on_the_command_line_is_one_line_exit_2_no_files(args, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        sys.exit(flipmap_entry([*SMALL, *args, "--out", str(tmp_path / "x")]))
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("dpwarp flipmap: error: --res: "), err
    assert list(tmp_path.iterdir()) == []


def test_a_volume_refuses_w_by_h_in_one_line(tmp_path, capsys):
    from dpwarp.cli.volume import entry as volume_entry

    code = volume_entry(["--system", "triple", "--res", "8,6", "--t-max", "1", "--out", str(tmp_path / "v")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "--res" in err and "8,6" in err, err
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------------ the grid


def test_tiles_cover_a_w_by_h_image_once():
    for res, ts in (((23, 10), 4), ((10, 23), 4), ((7, 3), 16)):
        w, h = res
        cover = np.zeros((h, w), dtype=int)
        for t in tiles(res, ts):
            cover[t.slices] += 1
        assert (cover == 1).all()
        # a mirrored run: the top H // 2 rows (and an odd H's middle row), every column, once
        top = np.zeros((h, w), dtype=int)
        for t in mirror_tiles(res, ts):
            top[t.slices] += 1
        assert (top[: h // 2 + h % 2] == 1).all() and (top[h // 2 + h % 2:] == 0).all()


def test_axes_and_pitch_of_a_w_by_h_window():
    p = RunParams(res=(4, 2), span1=2.0, span2=1.0, center1=0.5)
    th1, th2 = axes(p)
    assert pixel_size(p) == (1.0, 1.0)
    np.testing.assert_array_equal(th1, 0.5 + np.array([-1.5, -0.5, 0.5, 1.5]))
    np.testing.assert_array_equal(th2, [0.5, -0.5])  # row 0 is the largest θ2


def test_the_mirror_needs_both_axes_symmetric():
    assert mirror_refusal(RunParams(res=(13, 8), **BASE)) is None
    assert mirror_refusal(RunParams(res=(12, 9), **BASE)) is None
    assert "centred" in mirror_refusal(RunParams(res=(12, 9), center2=0.25, span2=2.5, **BASE))


# ------------------------------------------------------------------------------ the maps


@pytest.fixture(scope="module")
def square():
    """The 24² flip map of the window ±3 rad (pitch 0.25 rad), every pixel integrated."""
    return compute_map("flip", RunParams(res=24, **BASE), device="cpu", tile_size=8)


@pytest.mark.parametrize("res, span, block", [
    ((24, 16), (3.0, 2.0), np.s_[4:20, :]),  # wider than tall: rows 4 … 19 of the square
    ((14, 24), (1.75, 3.0), np.s_[:, 5:19]),  # taller than wide: columns 5 … 18
])
def test_a_w_by_h_map_is_the_block_of_the_square_map_with_its_pitch(square, res, span, block):
    p = RunParams(res=res, span1=span[0], span2=span[1], **BASE)
    assert pixel_size(p) == (0.25, 0.25)
    r = compute_map("flip", p, device="cpu", tile_size=8)
    assert r.values.shape == r.status.shape == (res[1], res[0])
    np.testing.assert_array_equal(r.values, square.values[block])
    np.testing.assert_array_equal(r.status, square.status[block])
    assert np.isfinite(r.values).any() and np.isnan(r.values).any()
    assert r.image().shape == (res[1], res[0], 3)
    # the figure shows the map with square pixel blocks: 21 px each (512 // 24), W x H blocks
    dw, dh = figure.display_size(res, 512)
    assert (dw, dh) == (21 * res[0], 21 * res[1])
    fig = r.figure()
    assert fig.shape[0] > dh and fig.shape[1] > dw
    assert (fig.shape[1] > fig.shape[0]) == (res[0] > res[1])
    assert f"{res[0]}x{res[1]} px" in repr(r)


@pytest.mark.parametrize("res", [(13, 8), (12, 9)], ids=["odd W, even H", "even W, odd H"])
def test_a_mirrored_w_by_h_map_is_the_full_map_bit_for_bit(res):
    p = RunParams(res=res, span1=2.9, span2=2.6, **BASE)
    half = compute_map("ftle", p, device="cpu", tile_size=4, symmetry=True)
    full = compute_map("ftle", p, device="cpu", tile_size=4)
    assert half.mirrored and not full.mirrored and half.values.shape == (res[1], res[0])
    np.testing.assert_array_equal(half.values, full.values)
    np.testing.assert_array_equal(half.status, full.status)
    assert half.pendulum_steps < full.pendulum_steps == half.covered_steps


# ------------------------------------------------------------------------------ the commands


def _files(folder: Path) -> dict:
    return {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}


def test_flipmap_writes_a_w_by_h_map_figure_pyramid_and_json(tmp_path, capsys):
    out = tmp_path / "m"
    assert flipmap_entry([*SMALL, "--res", "20,12", "--figure", "--pyramid", "on", "--out", str(out)]) == 0
    v = np.load(f"{out}.npy")
    assert v.shape == (12, 20) and v.dtype == np.float64
    r = compute_map("flip", RunParams(res=(20, 12), **BASE), device="cpu")  # the files hold the real map
    np.testing.assert_array_equal(v, r.values)
    assert cv2.imread(f"{out}.png").shape == (12, 20, 3)
    fig = cv2.imread(f"{out}.figure.png")
    assert fig.shape[1] > fig.shape[0]  # a map wider than tall in a figure wider than tall
    meta = json.loads(Path(f"{out}.json").read_text())
    assert meta["params"]["res"] == [20, 12] and sum(meta["status_counts"].values()) == 240
    assert meta["symmetry"]["mirrored"] and meta["symmetry"]["top_rows_computed"] == 6
    assert meta["symmetry"]["pixels_computed"] == meta["symmetry"]["pixels_mirrored"] == 120
    manifest = json.loads((tmp_path / "m.tiles" / "manifest.json").read_text())
    assert manifest["res"] == [20, 12] and manifest["key"]["params"]["res"] == [20, 12]
    assert '<Size Width="20" Height="12"/>' in Path(f"{out}.dzi").read_text()
    assert '"width": 20, "height": 12' in Path(f"{out}.html").read_text()
    assert sorted(p.name for p in (tmp_path / "m_files").iterdir())[-1] == "5"  # ⌈log2 20⌉: levels 0 … 5
    # the same command again: every tile reused, the same bytes
    before = _files(tmp_path)
    assert flipmap_entry([*SMALL, "--res", "20,12", "--figure", "--pyramid", "on", "--out", str(out)]) == 0
    after = _files(tmp_path)
    assert {k: v for k, v in after.items() if k != "m.json"} == {k: v for k, v in before.items() if k != "m.json"}
    # the other shape is another run: refused in that folder
    with pytest.raises(SystemExit) as e:
        sys.exit(flipmap_entry([*SMALL, "--res", "12,20", "--out", str(out)]))
    assert e.value.code == 2 and "res [20, 12] there, [12, 20] here" in capsys.readouterr().err


def test_res_n_n_is_the_square_run(tmp_path):
    """``--res 12,12`` is ``--res 12``: the same key, so the same tile folder and bytes."""
    for name in "ab":
        (tmp_path / name).mkdir()
    assert flipmap_entry([*SMALL, "--res", "12", "--map", "ftle", "--out", str(tmp_path / "a" / "m")]) == 0
    assert flipmap_entry([*SMALL, "--res", "12,12", "--map", "ftle", "--out", str(tmp_path / "b" / "m")]) == 0
    a, b = _files(tmp_path / "a"), _files(tmp_path / "b")
    assert {k: v for k, v in a.items() if k != "m.json"} == {k: v for k, v in b.items() if k != "m.json"}
    assert (tmp_path / "a/m.tiles/manifest.json").read_text().split('"key_sha256"')[1][:70] == \
        (tmp_path / "b/m.tiles/manifest.json").read_text().split('"key_sha256"')[1][:70]


def test_a_sensitivity_map_of_w_by_h_mirrored_is_the_full_maps_bytes(tmp_path):
    for name, extra in (("half", []), ("full", ["--no-symmetry"])):
        (tmp_path / name).mkdir()
        assert flipmap_entry([*SMALL, "--res", "9,14", "--map", "ftle", *extra, "--tile", "4",
                              "--out", str(tmp_path / name / "m")]) == 0
    half, full = _files(tmp_path / "half"), _files(tmp_path / "full")
    assert {k: v for k, v in half.items() if k != "m.json"} == {k: v for k, v in full.items() if k != "m.json"}
    assert np.load(tmp_path / "half" / "m.status.npy").shape == (14, 9)


def test_atlas_of_w_by_h_panels_and_its_redraw(tmp_path):
    out = tmp_path / "a"
    assert atlas_entry([*SMALL, "--res", "14,10", "--map", "energy", "--sweep", "model=point,rod",
                        "--out", str(out)]) == 0
    for k in (0, 1):
        assert np.load(tmp_path / "a.atlas" / f"panel_{k:03d}.npy").shape == (10, 14)
        assert json.loads((tmp_path / "a.atlas" / f"panel_{k:03d}.json").read_text())["params"]["res"] == [14, 10]
    img = cv2.imread(str(out) + ".png")
    assert atlas_entry(["--from-data", str(tmp_path / "a.atlas"), "--quiet", "--out", str(tmp_path / "b")]) == 0
    np.testing.assert_array_equal(cv2.imread(str(tmp_path / "b.png")), img)


def test_display_size_keeps_the_maps_aspect():
    assert figure.display_size(24, 512) == 504 and figure.display_size(1024, 512) == 512  # squares: as always
    assert figure.display_size((40, 10), 512) == (480, 120)  # 12 px a map pixel
    assert figure.display_size((2000, 1000), 512) == (512, 256)  # shrunk to 512 along the longer side
    assert figure.display_size((3, 5000), 512) == (1, 512)
    img = np.zeros((10, 40, 3), np.uint8)
    img[:, 20:] = 255
    shown = figure.scale_map(img, (480, 120))
    assert shown.shape == (120, 480, 3) and (shown[:, :240] == 0).all() and (shown[:, 240:] == 255).all()
