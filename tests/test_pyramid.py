"""Streamed PNG, Deep Zoom pyramid, viewer page, and the one-pass assembly from tiles."""

import io
import json
import re
import xml.etree.ElementTree as ET

import cv2
import numpy as np
import pytest

from dpwarp import pyramid
from dpwarp.pyramid import DeepZoomWriter, PngStreamWriter, assemble, dzi_levels, viewer_html, want_pyramid
from dpwarp.tilestore import TileStore


def test_image(h, w, seed=0):
    """Noise, flat areas and gradients: every PNG filter gets chosen somewhere."""
    rng = np.random.default_rng(seed)
    img = rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8)
    img[: h // 3] = (10, 200, 30)
    yy, xx = np.mgrid[0:h, 0:w]
    img[h // 3 : 2 * h // 3, :, 0] = (xx[h // 3 : 2 * h // 3] * 3) % 256
    img[h // 3 : 2 * h // 3, :, 1] = (yy[h // 3 : 2 * h // 3] * 5) % 256
    return img


test_image.__test__ = False


def png_bytes(img, band):
    f = io.BytesIO()
    w = PngStreamWriter(f, img.shape[1], img.shape[0])
    for r0 in range(0, img.shape[0], band):
        w.write_rows(img[r0 : r0 + band])
    w.close()
    return f.getvalue()


@pytest.mark.parametrize("h, w", [(1, 1), (37, 53), (64, 17)])
def test_png_stream_decodes_to_the_image(h, w):
    img = test_image(h, w)
    data = png_bytes(img, 5)
    out = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    assert out.shape == img.shape
    np.testing.assert_array_equal(out, img)


def test_png_bytes_do_not_depend_on_how_rows_arrive():
    img = test_image(70, 41)
    ref = png_bytes(img, 70)
    for band in (1, 3, 16, 17):
        assert png_bytes(img, band) == ref


def test_png_refuses_wrong_row_counts():
    f = io.BytesIO()
    w = PngStreamWriter(f, 8, 4)
    w.write_rows(np.zeros((3, 8, 3), np.uint8))
    with pytest.raises(ValueError):
        w.close()
    with pytest.raises(ValueError):
        w.write_rows(np.zeros((2, 8, 3), np.uint8))
    with pytest.raises(ValueError):
        w.write_rows(np.zeros((1, 9, 3), np.uint8))


def test_dzi_levels():
    assert dzi_levels(1, 1) == [(1, 1)]
    lv = dzi_levels(1000, 1000)
    assert len(lv) == 11 and lv[-1] == (1000, 1000) and lv[-2] == (500, 500) and lv[0] == (1, 1)
    assert dzi_levels(513, 513)[-2] == (257, 257)  # ceil at odd sizes


def halve(img):
    h, w = img.shape[:2]
    p = np.pad(img, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge").astype(np.uint16)
    return ((p[0::2, 0::2] + p[1::2, 0::2] + p[0::2, 1::2] + p[1::2, 1::2] + 2) // 4).astype(np.uint8)


def read_level(folder, level, w, h, tile):
    out = np.zeros((h, w, 3), np.uint8)
    for r in range(-(-h // tile)):
        for c in range(-(-w // tile)):
            t = cv2.imread(str(folder / str(level) / f"{c}_{r}.png"), cv2.IMREAD_UNCHANGED)
            assert t is not None, (level, c, r)
            assert t.shape[:2] == (min(tile, h - r * tile), min(tile, w - c * tile))
            out[r * tile : r * tile + t.shape[0], c * tile : c * tile + t.shape[1]] = t
    return out


@pytest.mark.parametrize("h, w, band", [(75, 75, 7), (64, 64, 64), (33, 50, 1)])
def test_deep_zoom_levels_are_box_averages(tmp_path, h, w, band):
    img = test_image(h, w, seed=3)
    dz = DeepZoomWriter(tmp_path / "m_files", w, h, tile=16)
    for r0 in range(0, h, band):
        dz.write_rows(img[r0 : r0 + band])
    dz.close()
    expect = img
    levels = dzi_levels(w, h)
    for L in range(len(levels) - 1, -1, -1):
        lw, lh = levels[L]
        assert expect.shape[:2] == (lh, lw)
        np.testing.assert_array_equal(read_level(tmp_path / "m_files", L, lw, lh, 16), expect)
        expect = halve(expect)
    n_files = sum(1 for _ in (tmp_path / "m_files").rglob("*.png"))
    assert n_files == dz.files == sum(-(-a // 16) * -(-b // 16) for a, b in levels)
    x = ET.fromstring(dz.dzi_xml())
    assert x.get("TileSize") == "16" and x.get("Overlap") == "0" and x.get("Format") == "png"
    size = x.find("{http://schemas.microsoft.com/deepzoom/2008}Size")
    assert (size.get("Width"), size.get("Height")) == (str(w), str(h))


def test_viewer_page_carries_the_pyramid_geometry():
    page = viewer_html("big<map>", 40000, 40000, axes={"x": [-3, 3], "y": [-3, 3], "x_label": "θ1", "y_label": "θ2"})
    cfg = json.loads(re.search(r"const C = (\{.*\});", page).group(1))
    assert cfg == {"width": 40000, "height": 40000, "tile": 256, "maxLevel": 16, "files": "big<map>_files/",
                   "axes": {"x": [-3, 3], "y": [-3, 3], "x_label": "θ1", "y_label": "θ2"}}
    assert "<title>big&lt;map&gt;</title>" in page and "http" not in page.replace("http://schemas", "")


def test_pyramid_policy(monkeypatch):
    assert not want_pyramid(1024, "auto") and want_pyramid(1024, "on") and not want_pyramid(1024, "off")
    assert want_pyramid(32768, "auto") and not want_pyramid(16384, "auto")
    assert want_pyramid(32769, "off")  # no PNG that large: the pyramid is the only image


KEY = {"map": "test"}


def stored(tmp_path, res, ts):
    rng = np.random.default_rng(5)
    v = rng.gamma(2.0, size=(res, res))
    v[rng.random(v.shape) < 0.2] = np.nan
    s = np.where(np.isnan(v), 3, 1).astype(np.int32)
    st = TileStore.open(tmp_path / "m.tiles", KEY, res, tile_size=ts)
    for t in st.tiles:
        rs, cs = t.slices
        st.save(t, v[rs, cs], s[rs, cs], 1)
    return st, v, s


def render(v, s):
    """Pixelwise colouring (log scale, fixed bounds), as assemble requires."""
    from dpwarp.render import scalar_to_bgr

    return scalar_to_bgr(v, 0.05, 10.0, "viridis", log=True, missing_color=(255, 255, 255))


def test_assemble_writes_every_output_from_tiles(tmp_path):
    res = 90
    st, v, s = stored(tmp_path, res, 32)
    with st:
        written = assemble(st, tmp_path / "m", render, pyramid=True, max_slab_bytes=res * 8 * 7,
                           extra={".json": b"{}\n"})
    names = sorted(p.name for p in written)
    assert names == ["m.dzi", "m.html", "m.json", "m.npy", "m.png", "m_files"]
    b = io.BytesIO()
    np.save(b, v)
    assert (tmp_path / "m.npy").read_bytes() == b.getvalue()
    np.testing.assert_array_equal(cv2.imread(str(tmp_path / "m.png")), render(v, s))
    top = len(dzi_levels(res, res)) - 1
    np.testing.assert_array_equal(read_level(tmp_path / "m_files", top, res, res, 256), render(v, s))
    # nothing temporary left
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.dzi", "m.html", "m.json", "m.npy", "m.png", "m.tiles", "m_files"]


def test_assemble_is_byte_identical_for_any_slab_size(tmp_path):
    st, v, s = stored(tmp_path, 50, 16)
    with st:
        assemble(st, tmp_path / "a", render, max_slab_bytes=1)
        assemble(st, tmp_path / "b", render, max_slab_bytes=1 << 20)
    for ext in (".npy", ".png"):
        assert (tmp_path / ("a" + ext)).read_bytes() == (tmp_path / ("b" + ext)).read_bytes()


def test_no_png_beyond_the_limit(tmp_path, monkeypatch):
    monkeypatch.setattr(pyramid, "PNG_MAX_PIXELS", 40 * 40)
    st, v, s = stored(tmp_path, 50, 16)
    with st:
        written = assemble(st, tmp_path / "m", render, pyramid=want_pyramid(50, "off"))
    assert sorted(p.name for p in written) == ["m.dzi", "m.html", "m.npy", "m_files"]


def test_failed_assembly_leaves_old_outputs_and_no_temporaries(tmp_path):
    st, v, s = stored(tmp_path, 50, 16)
    with st:
        assemble(st, tmp_path / "m", render, pyramid=True)
        before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
        calls = []

        def bad_render(v, s):
            calls.append(1)
            if len(calls) == 3:
                raise KeyboardInterrupt
            return render(v, s) // 2

        with pytest.raises(KeyboardInterrupt):
            assemble(st, tmp_path / "m", bad_render, pyramid=True, max_slab_bytes=1)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()} == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_stale_temporaries_of_a_killed_assembly_are_cleaned(tmp_path):
    from dpwarp.output import temp_tag

    st, v, s = stored(tmp_path, 20, 16)
    tag, other = temp_tag(tmp_path / "m"), temp_tag(tmp_path / "m.npy")
    stale = [tmp_path / f".m.npy.dpw-{tag}-0000000a.tmp", tmp_path / f".m.png.dpw-{tag}-0000000b.tmp",
             tmp_path / f".m.json.dpw-{tag}-0000000c.tmp"]
    for p in stale:
        p.write_bytes(b"partial")
    (tmp_path / f".m_files.dpw-{tag}-0000000d.tmp").mkdir()
    # not ours to delete: another prefix's temporaries, and files that only look like ours
    keep = [tmp_path / ".m2.npy.x5.tmp", tmp_path / ".m.npy.npy.x.tmp", tmp_path / f".m.npy.npy.dpw-{other}-0000000e.tmp",
            tmp_path / ".m.npy.x1.tmp"]
    for p in keep:
        p.write_bytes(b"x")
    with st:
        assemble(st, tmp_path / "m", render)
    assert not any(p.exists() for p in stale) and not (tmp_path / f".m_files.dpw-{tag}-0000000d.tmp").exists()
    assert all(p.exists() for p in keep)


def _chromium():
    import shutil

    return shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


@pytest.mark.slow
@pytest.mark.skipif(not _chromium(), reason="needs a headless Chromium")
def test_viewer_shows_the_pyramid_in_a_browser(tmp_path):
    """The HTML viewer, in headless Chromium from file://, shows the full-resolution pixels
    at zoom 1 and the coarse level when zoomed out (deep link #x=…&y=…&z=…)."""
    import subprocess

    h = w = 1000
    img = test_image(h, w, seed=9)
    dz = DeepZoomWriter(tmp_path / "v_files", w, h)
    dz.write_rows(img)
    dz.close()
    (tmp_path / "v.html").write_text(viewer_html("v", w, h))

    def shot(frag, size=(400, 300)):
        png = tmp_path / "shot.png"
        subprocess.run([_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                        f"--window-size={size[0]},{size[1]}", "--virtual-time-budget=5000",
                        "--force-device-scale-factor=1", f"--screenshot={png}", f"file://{tmp_path}/v.html#{frag}"],
                       capture_output=True, timeout=120, check=True)
        return cv2.imread(str(png))

    s = shot("x=500&y=450&z=1")  # window 400×300 around (500, 450): image x 300…700, y 300…600
    np.testing.assert_array_equal(s[:250], img[300:550, 300:700])  # above the info line
    s = shot("x=500&y=500&z=0.25")  # level max−2, whole image 250 px wide in the middle
    lv = halve(halve(img))
    assert np.abs(s[25:225, 75:325].astype(int) - lv[:200, :].astype(int)).mean() < 8  # smoothed drawing
