"""The sensitivity atlas: sweeps, saved data, the figure's layout (pixel checks) and
byte-identical re-rendering from the saved data."""

import json
import sys

import cv2
import numpy as np
import pytest

from dpwarp import figure
from dpwarp.atlas import (
    RenderSettings,
    Sweep,
    compute_atlas,
    data_folder,
    grid_shape,
    load_atlas,
    parse_sweep,
    plan,
    render_atlas,
)
from dpwarp.cli.atlas import entry
from dpwarp.kernels.status import Status
from dpwarp.maps import TRUST_PALETTE, ColorScale, MapOptions, compute_map, map_image
from dpwarp.params import ParamError, RunParams
from dpwarp.render import colormap_lut

BASE = ["--res", "12", "--t-max", "4", "--dt", "0.05", "--quiet"]


def test_parse_sweep():
    assert parse_sweep("m2/m1=0.5,1,2") == Sweep("m2/m1", (0.5, 1.0, 2.0))
    assert parse_sweep("model=point,rod") == Sweep("model", ("point", "rod"))
    assert parse_sweep("renorm=1,10") == Sweep("renorm", (1, 10))
    for bad in ("m2/m1", "foo=1", "m2/m1=", "m2/m1=1,,2", "m2/m1=-1", "m2/m1=x", "model=cat", "m2/m1=1,1",
                "renorm=1.5", "dt=nan"):
        with pytest.raises(ParamError) as e:
            parse_sweep(bad)
        assert e.value.option == "--sweep"


def test_plan_puts_the_first_sweep_along_the_columns():
    base = RunParams(model="point", m1=2.0, l1=1.5, res=8, t_max=1, dt=0.1)
    sweeps = [parse_sweep("m2/m1=0.5,1,2"), parse_sweep("l2/l1=1,3")]
    panels = plan("ftle", base, MapOptions(), sweeps)
    assert grid_shape(sweeps) == (2, 3)
    assert [(p.row, p.col) for p in panels] == [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 2)]
    assert [p.params.m2 for p in panels] == [1.0, 2.0, 4.0] * 2
    assert [p.params.l2 for p in panels] == [1.5] * 3 + [4.5] * 3
    assert panels[4].label == "m2/m1=1  l2/l1=3"
    with pytest.raises(ParamError, match="both set m2"):
        plan("ftle", base, MapOptions(), [parse_sweep("m2/m1=1,2"), parse_sweep("m2=1,2")])
    with pytest.raises(ParamError, match="dt=5"):
        plan("ftle", base, MapOptions(), [parse_sweep("dt=0.1,5")])  # dt > t_max
    with pytest.raises(ParamError, match="delta0"):
        plan("horizon", base, MapOptions(), [parse_sweep("precision=float64,float32")])


def _ink(img, box):
    x, y, w, h = box
    region = img[y:y + h, x:x + w].astype(int)
    return int((region.sum(axis=2) < 300).sum())


def test_atlas_figure_layout_and_saved_data(tmp_path, device):
    out = tmp_path / "ftle_atlas"
    rc = entry(["--map", "ftle", "--model", "point", "--sweep", "m2/m1=0.5,2", "--sweep", "l2/l1=0.5,1,2",
                "--device", device, "--out", str(out)] + BASE)
    assert rc == 0
    png = out.with_name("ftle_atlas.png")
    folder = data_folder(out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ftle_atlas.atlas", "ftle_atlas.png"]
    meta = json.loads((folder / "atlas.json").read_text())
    assert (meta["rows"], meta["cols"], len(meta["panels"])) == (3, 2, 6)
    img = cv2.imread(str(png))
    lay = meta["layout"]
    assert lay["figure_size"] == [img.shape[1], img.shape[0]]
    assert _ink(img, lay["title"]) > 50

    lut = colormap_lut("inferno")
    maps = []
    for k, (entry_, pl) in enumerate(zip(meta["panels"], lay["panels"])):
        pm = json.loads((folder / f"{entry_['file']}.json").read_text())
        values = np.load(folder / f"{entry_['file']}.npy")
        status = np.load(folder / f"{entry_['file']}.status.npy")
        assert values.shape == status.shape == (12, 12) and values.dtype == np.float64 and status.dtype == np.int32
        # the saved map is the real one: recompute the panel directly
        p = RunParams(**pm["params"])
        direct = compute_map("ftle", p, MapOptions(**pm["options"]), device)
        np.testing.assert_array_equal(values, direct.values)
        assert pm["map_units"] == "1/sqrt(l1/g)" and pm["label"] == entry_["label"]
        # grid placement: row-major, first sweep along the columns
        assert (entry_["row"], entry_["col"]) == divmod(k, 2)
        # the map box holds exactly the map, coloured with the shared scale, in pixel blocks
        sc = ColorScale(**lay["color_scales"][k])
        x, y, w, h = pl["map"]
        assert w == h == 252  # 12 px × 21
        want = cv2.resize(map_image("ftle", values, status, sc), (w, h), interpolation=cv2.INTER_NEAREST)
        np.testing.assert_array_equal(img[y:y + h, x:x + w], want)
        assert "bar" not in pl  # the panels share one colour scale: one colourbar for all
        assert _ink(img, pl["title"]) > 20
        assert _ink(img, [x, y + h + 2, w, 30]) > 30  # theta1 tick labels and axis name
        assert _ink(img, [x - 40, y, 38, h]) > 30  # theta2 tick labels
        maps.append(values)
    # one shared colour range over all panels, in one colourbar: the colormap, top = high end
    assert len({json.dumps(s) for s in lay["color_scales"]}) == 1
    bx, by, bw, bh = lay["bar"]
    col = img[by:by + bh, bx + bw // 2]
    idx = np.rint((1.0 - np.arange(bh) / (bh - 1)) * 255).astype(int)
    np.testing.assert_array_equal(col, lut[idx])
    assert _ink(img, [bx + bw, by - 20, 60, bh + 20]) > 40  # tick labels and the units above
    xs = sorted({pl["map"][0] for pl in lay["panels"]})
    ys = sorted({pl["map"][1] for pl in lay["panels"]})
    assert len(xs) == 2 and len(ys) == 3
    # different physics in different panels
    assert not np.array_equal(maps[0], maps[1])


def test_from_data_reproduces_the_png_bytes(tmp_path, device):
    out = tmp_path / "h"
    assert entry(["--map", "horizon", "--sweep", "model=point,rod", "--t-max", "30", "--device", device,
                  "--out", str(out), "--res", "10", "--dt", "0.05", "--quiet"]) == 0
    first = (tmp_path / "h.png").read_bytes()
    for src in ("h.atlas", "h", "h.png"):
        again = tmp_path / f"again_{src.replace('.', '_')}"
        assert entry(["--from-data", str(tmp_path / src), "--out", str(again), "--quiet"]) == 0
        assert again.with_name(again.name + ".png").read_bytes() == first
        assert not data_folder(again).exists()
    # a render setting may change on the way
    bigger = tmp_path / "bigger"
    assert entry(["--from-data", str(tmp_path / "h.atlas"), "--out", str(bigger), "--panel", "120", "--quiet"]) == 0
    assert bigger.with_name("bigger.png").read_bytes() != first
    # rerunning into the same name replaces the atlas (folder and figure) in place
    assert entry(["--map", "horizon", "--sweep", "model=point", "--t-max", "30", "--device", device,
                  "--out", str(out), "--res", "10", "--dt", "0.05", "--quiet"]) == 0
    assert len(json.loads((tmp_path / "h.atlas" / "atlas.json").read_text())["panels"]) == 1
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_atlas_scale_fixed_by_hand_is_every_panels_and_is_saved(tmp_path, device, capsys):
    args = ["--map", "horizon", "--sweep", "model=point,rod", "--t-max", "30", "--device", device,
            "--res", "10", "--dt", "0.05", "--quiet"]
    assert entry([*args, "--scale", "0.5,20", "--out", str(tmp_path / "h")]) == 0
    meta = json.loads((tmp_path / "h.atlas" / "atlas.json").read_text())
    assert meta["render"]["range"] == [0.5, 20.0] and meta["render"]["scale"] == "shared"
    assert meta["layout"]["color_scales"] == [{"lo": 0.5, "hi": 20.0, "log": True, "colormap": "viridis"}] * 2
    first = (tmp_path / "h.png").read_bytes()
    # re-drawn from the data: the same scale (saved), or another given on the way, or fitted again
    assert entry(["--from-data", str(tmp_path / "h.atlas"), "--out", str(tmp_path / "a"), "--quiet"]) == 0
    assert (tmp_path / "a.png").read_bytes() == first
    assert entry(["--from-data", str(tmp_path / "h.atlas"), "--out", str(tmp_path / "b"), "--scale", "shared",
                  "--quiet"]) == 0
    assert (tmp_path / "b.png").read_bytes() != first
    # bad ranges: one line, exit 2, before any work
    for bad in (["--scale", "20,0.5"], ["--scale", "0,20"], ["--scale", "nan,1"], ["--scale", "tight"]):
        with pytest.raises(SystemExit) as e:
            sys.exit(entry([*args, *bad, "--out", str(tmp_path / "bad")]))
        err = capsys.readouterr().err.strip()
        assert e.value.code == 2 and len(err.splitlines()) == 1 and "--scale" in err, err
    assert entry(["--from-data", str(tmp_path / "h.atlas"), "--out", str(tmp_path / "c"), "--scale", "0,1"]) == 2
    assert not list(tmp_path.glob("bad*")) and not (tmp_path / "c.png").exists()


def test_trust_atlas_has_a_legend(tmp_path, device):
    base = RunParams(model="point", res=10, t_max=30, dt=0.05)
    sweeps = [parse_sweep("l2/l1=0.5,1")]
    panels = plan("trust", base, MapOptions(), sweeps)
    data = compute_atlas("trust", panels, sweeps, base, MapOptions(), RenderSettings(panel=100), device)
    img, lay = render_atlas(data)
    assert all("bar" not in pl for pl in lay["panels"])  # the same legend for both: drawn once
    bx, by, bw, bh = lay["bar"]
    # every code of the palette a fixed-step flip comparison can give (all but the step limit)
    entries = [e for e in TRUST_PALETTE if e[0] != Status.STEP_LIMIT]
    line = bh // len(entries)
    for k, (_, color, _) in enumerate(entries):
        # the centre of each swatch is its palette colour, with its label to the right
        yc = by + k * line + 6
        assert tuple(img[yc, bx + 6]) == color
        assert _ink(img, [bx + bw + 4, yc - 6, 120, 12]) > 10


def test_trust_atlas_of_the_ftle_sweeps_the_tolerance(tmp_path, device):
    """A trust map of the FTLE over two tolerances: the tighter one trusts fewer starts, the
    panels' titles give the tolerance in 1/time unit, each panel's legend (titled with its
    tolerance) has the three codes it can show (trusted, untrusted, non-finite)."""
    from dpwarp.atlas import panel_title
    from dpwarp.kinds import MAP_KINDS

    base = RunParams(model="point", res=10, t_max=30, dt=0.05)
    options = MapOptions(trust_on="ftle")
    sweeps = [parse_sweep("trust_tol=1e-7,1e-3")]
    panels = plan("trust", base, options, sweeps)
    data = compute_atlas("trust", panels, sweeps, base, options, RenderSettings(panel=100), device)
    tight, loose = ((pd.status == 8).sum() for pd in data.panels)
    assert 0 < tight < loose
    assert panel_title("trust", [("trust_tol", 1e-3)], base, options) == "tol = 0.001 √(g/l₁)"  # 1/time unit
    img, lay = render_atlas(data)
    entries = MAP_KINDS["trust"].legend(base, MAP_KINDS["trust"].options_of(options))
    assert [c for c, _, _ in entries] == [8, 10, 4]
    for pl in lay["panels"]:  # a legend a panel: its title names the panel's tolerance
        bx, by, bw, bh = pl["bar"]
        line = bh // len(entries)
        for k, (_, color, _) in enumerate(entries):
            yc = by + k * line + 6
            assert tuple(img[yc, bx + 6]) == color


def test_figure_ticks():
    assert figure.nice_ticks(-3, 3) == [-3, -2, -1, 0, 1, 2, 3]
    assert figure.axis_ticks(-2.2, 2.8) == [-2, -1, 0, 1, 2, 2.8]
    assert figure.log_ticks(1e-9, 1e-3) == [1e-9, 1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3]
    assert figure.log_ticks(17, 40) == [20, 25, 30, 35, 40]
    assert figure.format_tick(1e-6, [1e-7, 1e-6]) == "10⁻⁶"


def test_atlas_renders_from_data_alone(tmp_path, device):
    """The figure depends on the saved arrays and JSON only: reload and redraw in memory."""
    out = tmp_path / "e"
    assert entry(["--map", "energy", "--sweep", "dt=0.05,0.1", "--device", device, "--out", str(out)] + BASE[:4]
                 + ["--quiet"]) == 0
    data = load_atlas(data_folder(out))
    img, _ = render_atlas(data)
    assert cv2.imencode(".png", img)[1].tobytes() == (tmp_path / "e.png").read_bytes()
    # energy drift is smaller with the smaller step, panel by panel
    assert np.nanmax(data.panels[0].values) < np.nanmax(data.panels[1].values)
