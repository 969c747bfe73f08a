"""The labelled figures' typography, without integrating anything: text drawn with the bundled
font (Greek letters, sub- and superscripts), titles that name the map and the system once,
the bands legend of a given t_max, units where they mean something, one key for an atlas
whose panels share it, and a missing or damaged font as one clear line."""

import dataclasses
from pathlib import Path

import cv2
import numpy as np
import pytest

import dpwarp
from dpwarp import figure, render, typeset
from dpwarp.atlas import (AtlasData, PanelData, RenderSettings, figure_titles, panel_title, parse_sweep, plan,
                          render_atlas)
from dpwarp.kinds import MAP_KINDS, MapOptions, color_scale, map_image
from dpwarp.params import RunParams


def _ink(img, box=None):
    """Pixels darker than the paper inside ``box`` (the whole image without one)."""
    region = img if box is None else img[box.slices()]
    return int((region.astype(int).sum(axis=2) < 3 * 250).sum())


def _found(haystack, needle) -> bool:
    """``needle`` occurs pixel for pixel in ``haystack`` (at the best match of a template search)."""
    r = cv2.matchTemplate(haystack.astype(np.float32), needle.astype(np.float32), cv2.TM_SQDIFF)
    x, y = cv2.minMaxLoc(r)[2]
    return np.array_equal(haystack[y:y + needle.shape[0], x:x + needle.shape[1]], needle)


def test_the_font_is_the_installed_packages_own():
    path = typeset.font_path()
    assert path.is_file() and path.parent == Path(dpwarp.__file__).resolve().parent / "fonts"
    assert (path.parent / "LICENSE-DejaVu.txt").is_file()
    assert typeset.font(13).getname() == ("DejaVu Sans", "Book")


def test_a_greek_label_is_its_own_glyphs_and_inks_its_box():
    def drawn(text):
        img = figure.blank(40, 160)
        return img, figure.put_text(img, text, 10, 25)

    greek, box = drawn("θ₁ [rad]")
    ascii_, abox = drawn("theta1 [rad]")
    assert box.w < abox.w  # θ₁ is narrower than "theta1"
    inside = _ink(greek, box)
    assert inside > 40 and _ink(greek) == inside  # all the ink lies in the box the text reports
    # the first glyph is θ, not the fallback's "t": the columns it covers differ
    theta_w = typeset.width("θ", figure.TEXT_SIZE)
    cols = slice(box.x, box.x + theta_w)
    assert not np.array_equal(greek[:, cols], ascii_[:, cols])
    # anti-aliased: grey levels between ink and paper, not two colours
    assert len(np.unique(greek[box.slices()][:, :, 0])) > 10
    # the subscript is a smaller 1 set lower, not the font's tiny ₁ glyph
    assert typeset.runs("θ₁", 13) == [("θ", 13, 0), ("1", 9, 3)]
    assert typeset.runs("10⁻⁶", 13) == [("10", 13, 0), ("−6", 9, -5)]


def test_a_figure_carries_the_greek_axis_labels():
    p = RunParams(res=16, t_max=20.0)
    values = np.linspace(0.5, 20.0, 256).reshape(16, 16)
    scale = color_scale("flip", [values], p)
    side = figure.map_side("flip", scale.lo, scale.hi, True, scale.colormap, p.time_unit_label, 256, t_max=p.t_max)
    fig = figure.map_figure(map_image("flip", values, np.zeros((16, 16), np.int32), scale),
                            figure.map_title("flip", p.model), figure.figure_subtitle(p, "flip"),
                            p.theta1_edges(), p.theta2_edges(), side, 256)
    label = figure.blank(30, 120)
    box = figure.put_text(label, figure.X_LABEL, 2, 20)
    assert figure.X_LABEL == "θ₁ [rad]" and _found(fig, label[box.slices()])
    assert _found(fig, figure.vertical_text(figure.Y_LABEL)[1:-1, 1:-1])  # θ₂, read bottom to top
    head = figure.blank(30, 200)
    hbox = figure.put_text(head, "flip time [√(l₁/g)]", 2, 20)
    assert _found(fig, head[hbox.slices()])  # the colourbar's unit is typeset


def test_ticks_and_numbers_are_typeset():
    assert figure.format_tick(1e-6, [1e-7, 1e-6]) == "10⁻⁶"
    assert figure.format_tick(2e-6, [1e-6, 2e-6]) == "2×10⁻⁶"
    assert figure.format_tick(-2.0, [-2.0, 0.0, 2.0]) == "−2"
    assert typeset.number(1e-9) == "10⁻⁹" and typeset.number(0.01) == "0.01" and typeset.number(30.0) == "30"
    assert typeset.number(1000.0) == "1000" and typeset.number(2500.0) == "2500" and typeset.number(-0.25) == "−0.25"
    assert typeset.number(1e4) == "10⁴" and typeset.number(3e-5) == "3×10⁻⁵"
    assert typeset.unit("sqrt(l1/g)") == "√(l₁/g)" and typeset.unit("1/sqrt(l1/g)") == "√(g/l₁)"


@pytest.mark.parametrize("kind", list(MAP_KINDS))
@pytest.mark.parametrize("model", ["rod", "point"])
def test_titles_name_the_map_and_the_system_once(kind, model):
    p = RunParams(model=model, res=8, t_max=5.0)
    title, sub = figure.map_title(kind, model), figure.figure_subtitle(p, kind)
    what = MAP_KINDS[kind].title.lower()
    words = (title + " " + sub).lower()
    assert words.count(what) == 1
    assert words.count("double pendulum") == 1 and "model" not in words
    assert model not in sub and f"({kind})" not in title
    assert "tₘₐₓ = 5 √(l₁/g)" in sub


def test_atlas_titles_leave_the_swept_settings_to_the_panels():
    base = RunParams(model="point", res=8, t_max=5.0, dt=0.05)
    sweeps = [parse_sweep("model=point,rod"), parse_sweep("tol=0.01,0.1")]
    title, sub = figure_titles("horizon", base, MapOptions(), sweeps)
    assert title == "Predictability horizon: double pendulum" and "tol" not in sub and "δ₀ = 10⁻⁹ rad" in sub
    title, sub = figure_titles("ftle", base, MapOptions(), [parse_sweep("t_max=5,10")])
    assert title == "Finite-time Lyapunov exponent: double pendulum of point masses"
    assert "tₘₐₓ" not in sub and "Δt = 0.05" in sub
    title = panel_title("ftle", (("t_max", 10.0), ("m2/m1", 0.5)), base, MapOptions())
    assert title == "tₘₐₓ = 10 √(l₁/g), m₂/m₁ = 0.5"
    assert panel_title("trust", (("trust_tol", 0.01),), base, MapOptions(trust_on="state")) == "tol = 0.01 rad"
    assert panel_title("ftle", (), base, MapOptions()) == ""  # no sweep: the figure's title says it all


@pytest.mark.parametrize("t_max, labels", [
    (5.0, ["t ≤ 5", "no flip by t = 5"]),
    (100.0, ["t ≤ 10", "10 < t ≤ 100", "no flip by t = 100"]),
    (150.0, ["t ≤ 10", "10 < t ≤ 100", "100 < t ≤ 150", "no flip by t = 150"]),
    (1e5, ["t ≤ 10", "10 < t ≤ 100", "100 < t ≤ 1000", "1000 < t ≤ 10⁴", "no flip by t = 10⁴"]),
])
def test_the_bands_legend_lists_the_reachable_bands(t_max, labels):
    reach = render.reachable_bands(t_max)
    assert [c for _, _, c in reach] == [c for _, c in render.WIKIPEDIA_BANDS][:len(labels) - 1]
    img, box = figure.bands_side(t_max, "sqrt(l1/g)", 100)
    # one swatch per entry down the swatch column: the band colours, then white (no flip)
    line = box.h // len(labels)
    swatches = [tuple(int(v) for v in img[box.y + 6 + k * line, box.x + 6]) for k in range(len(labels))]
    assert swatches == [c for _, _, c in reach] + [render.NEVER_COLOR]
    for _, color in render.WIKIPEDIA_BANDS[len(reach):]:  # the unreachable bands are not drawn at all
        assert not (img == np.array(color, np.uint8)).all(axis=2).any()
    # the legend's text is exactly these labels (under the title with the unit)
    want, _ = figure.legend([(c, lbl) for (_, _, c), lbl in zip(reach, labels)] + [(render.NEVER_COLOR, labels[-1])],
                            100, "flip time t [√(l₁/g)]")
    assert np.array_equal(img, want)


def test_units_only_where_they_mean_something():
    p = RunParams(res=8, t_max=5.0)
    heads = {k: mk.key_title(mk.units(p, mk.options()), mk.options()) for k, mk in MAP_KINDS.items()}
    assert heads["flip"] == "flip time [√(l₁/g)]" and heads["ftle"] == "λ [√(g/l₁)]"
    assert heads["energy"] == "max |E − E₀| / (max V − min V)"  # a pure number
    assert heads["trust"] == "flip times agree within 0.001 √(l₁/g)"  # the tolerance carries the unit
    state = MapOptions(trust_on="state")
    assert MAP_KINDS["trust"].key_title("rad", state) == "final angles agree within 0.001 rad"
    # no NaN in the map: no NaN swatch under the bar
    with_nan, _ = figure.map_side("ftle", 0.0, 1.0, False, "inferno", "1/sqrt(l1/g)", 100)
    without, _ = figure.map_side("ftle", 0.0, 1.0, False, "inferno", "1/sqrt(l1/g)", 100, show_missing=False)
    assert with_nan.shape[0] > without.shape[0]


def _atlas(kind, sweeps, render_settings, options=MapOptions()):
    """An atlas of made-up maps (no integration): the plan's panels with values from a ramp."""
    base = RunParams(model="point", res=10, t_max=4.0, dt=0.05)
    sweeps = [parse_sweep(s) for s in sweeps]
    panels = plan(kind, base, options, sweeps)
    mk = MAP_KINDS[kind]
    out = []
    for k, pl in enumerate(panels):
        values = np.linspace(0.1, 1.0 + k, 100).reshape(10, 10)
        code = int(mk.legend(pl.params, mk.options_of(pl.options))[k % 2][0]) if mk.legend else 0
        status = np.full((10, 10), code, np.int32)
        meta = {"panel": k, "label": pl.label, "combo": [[a, v] for a, v in pl.combo], "params": pl.params.to_dict(),
                "options": pl.options.to_dict(), "map_units": mk.units(pl.params, mk.options_of(pl.options)),
                "theta1_range": list(pl.params.theta1_edges()), "theta2_range": list(pl.params.theta2_edges())}
        out.append(PanelData(meta, values, status))
    title, subtitle = figure_titles(kind, base, options, sweeps)
    rows = len(sweeps[1].values) if len(sweeps) > 1 else 1
    meta = {"map": kind, "title": title, "subtitle": subtitle, "rows": rows, "cols": len(sweeps[0].values),
            "render": dataclasses.asdict(render_settings), "panels": [{"file": p.name} for p in panels]}
    return AtlasData(meta, out)


def _coloured(img):
    """Pixels that are not grey (text, ticks and frames are all grey)."""
    b, g, r = (img[:, :, i].astype(int) for i in range(3))
    return (b != g) | (g != r)


@pytest.mark.parametrize("kind", ["ftle", "trust"])
def test_an_atlas_whose_panels_share_a_key_draws_it_once(kind):
    settings = RenderSettings(panel=100)
    img, lay = render_atlas(_atlas(kind, ["m2/m1=0.5,2", "l2/l1=1,2"], settings), settings)
    assert lay["bar"] is not None and all("bar" not in pl for pl in lay["panels"])
    x, y, w, h = lay["bar"]
    first, last = lay["panels"][0]["map"], lay["panels"][-1]["map"]
    assert y == first[1] and x > last[0] + last[2]  # level with the top row, right of the grid
    # no colour anywhere but in the maps and the one key
    colour = _coloured(img)
    for pl in lay["panels"]:
        mx, my, mw, mh = pl["map"]
        colour[my:my + mh, mx:mx + mw] = False
    key_x = x - 1
    colour[:, key_x:] = False
    assert not colour.any()
    assert _coloured(img[:, key_x:]).sum() >= (h * w if kind == "ftle" else 4 * 11 * 11)  # the bar, or 4 swatches
    if kind == "ftle":
        assert h == last[1] + last[3] - first[1]  # the bar spans every row of maps


def _count(haystack, needle) -> int:
    """How often ``needle`` occurs pixel for pixel in ``haystack``."""
    r = cv2.matchTemplate(haystack.astype(np.float32), needle.astype(np.float32), cv2.TM_SQDIFF)
    hits = [(y, x) for y, x in np.argwhere(r < 1000.0)  # (the search is in float: near zero)
            if np.array_equal(haystack[y:y + needle.shape[0], x:x + needle.shape[1]], needle)]
    return len(hits)


def test_an_atlas_names_its_axes_on_the_outer_panels():
    settings = RenderSettings(panel=100)
    img, _ = render_atlas(_atlas("ftle", ["m2/m1=0.5,1,2", "l2/l1=1,2"], settings), settings)  # 2 rows × 3 columns
    label = figure.blank(30, 120)
    box = figure.put_text(label, figure.X_LABEL, 2, 20)
    assert _count(img, label[box.slices()]) == 3  # under the lowest panel of each column
    assert _count(img, figure.vertical_text(figure.Y_LABEL)[1:-1, 1:-1]) == 2  # left of each row


def test_an_atlas_with_a_scale_per_panel_has_a_bar_per_panel():
    settings = RenderSettings(panel=100, scale="panel")
    img, lay = render_atlas(_atlas("ftle", ["m2/m1=0.5,2"], settings), settings)
    assert lay["bar"] is None and all("bar" in pl for pl in lay["panels"])
    lut = render.colormap_lut("inferno")
    for pl in lay["panels"]:
        bx, by, bw, bh = pl["bar"]
        idx = np.rint((1.0 - np.arange(bh) / (bh - 1)) * 255).astype(int)
        assert np.array_equal(img[by:by + bh, bx + bw // 2], lut[idx])
    # small panels: a title wider than its map stays clear of the panel's key and inside the figure
    img, lay = render_atlas(_atlas("ftle", ["m2/m1=0.5,2", "l2/l1=0.5,2"], settings), RenderSettings(panel=40,
                                                                                                 scale="panel"))
    for pl in lay["panels"]:
        tx, _, tw, _ = pl["title"]
        assert tw > pl["map"][2] and 0 <= tx and tx + tw < pl["bar"][0] - 1
    # a legend that differs between panels (the tolerance is swept) is drawn per panel too
    img, lay = render_atlas(_atlas("trust", ["trust_tol=0.001,0.01"], RenderSettings(panel=100)))
    assert lay["bar"] is None and all("bar" in pl for pl in lay["panels"])
    # and where the solver is swept: each panel keys the codes of its own run (a step limit
    # only for the adaptive one), one swatch a line
    img, lay = render_atlas(_atlas("trust", ["integrator=rk4,dopri54"], RenderSettings(panel=100)))
    assert lay["bar"] is None
    fixed, adaptive = (pl["bar"][3] for pl in lay["panels"])
    assert adaptive == fixed * 7 // 6


@pytest.fixture
def broken_font(tmp_path, monkeypatch):
    """Point the figures at a font file that :func:`typeset.font` cannot read."""
    def use(path):
        monkeypatch.setattr(typeset, "font_path", lambda: path)
        typeset.font.cache_clear()
        typeset.metrics.cache_clear()
    yield use
    monkeypatch.undo()
    typeset.font.cache_clear()
    typeset.metrics.cache_clear()


def test_a_missing_or_damaged_font_is_one_clear_line(tmp_path, broken_font, capsys):
    damaged = tmp_path / "DejaVuSans.ttf"
    damaged.write_bytes(b"not a font" * 100)
    for path in (tmp_path / "missing.ttf", damaged):
        broken_font(path)
        with pytest.raises(typeset.FontError) as e:
            figure.put_text(figure.blank(20, 20), "θ", 1, 15)
        msg = str(e.value)
        assert "\n" not in msg and str(path) in msg and "reinstall dpwarp" in msg
    # the commands say so in one line, exit 1, before any work
    from dpwarp.cli.atlas import entry as atlas
    from dpwarp.cli.flipmap import entry as flipmap

    capsys.readouterr()
    assert atlas(["--from-data", str(tmp_path / "none"), "--out", str(tmp_path / "a"), "--quiet"]) == 1
    assert flipmap(["--res", "8", "--t-max", "1", "--figure", "--out", str(tmp_path / "m"), "--quiet"]) == 1
    lines = capsys.readouterr().err.strip().split("\n")
    assert len(lines) == 2 and all("figure font" in ln and str(damaged) in ln for ln in lines), lines
    assert not list(tmp_path.glob("m*")) and not list(tmp_path.glob("a*"))
