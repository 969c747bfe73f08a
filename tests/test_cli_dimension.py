"""``dpwarp dimension`` on a small real flip map (CPU, 128², t_max 20): D strictly between 1 and 2,
the same from a saved map as computed, its files, and every kind of bad input as one line."""

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from dpwarp import boundary
from dpwarp.cli.dimension import entry
from dpwarp.cli.flipmap import entry as flipmap_entry
from dpwarp.grid import pixel_size
from dpwarp.params import RunParams

MAP = ["--res", "128", "--t-max", "20", "--dt", "0.02", "--device", "cpu"]


@pytest.fixture(scope="module")
def flip_map(tmp_path_factory):
    out = tmp_path_factory.mktemp("map") / "map"
    assert flipmap_entry([*MAP, "--quiet", "--out", str(out)]) == 0
    return out


def run(args) -> int:
    """The exit code of ``dpwarp dimension ARGS`` in this process (argparse's refusals exit)."""
    try:
        return entry(args)
    except SystemExit as e:
        return e.code


def one_error_line(capsys, option: str) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("dpwarp dimension: error: ") and option in lines[0], lines[0]
    assert "(see --help)" in lines[0] or lines[0].startswith(f"dpwarp dimension: error: {option}: "), lines[0]
    return lines[0]


def test_real_map_dimension_lies_strictly_between_one_and_two(flip_map, tmp_path, capsys):
    out = tmp_path / "dim"
    assert entry(["--from", str(flip_map), "--out", str(out), "--quiet"]) == 0
    said = capsys.readouterr().out  # the estimate is the command's output, even with --quiet
    meta = json.loads((tmp_path / "dim.json").read_text())
    lo, hi = meta["dimension_interval"]
    assert 1.0 < lo <= meta["dimension"] <= hi < 2.0, meta
    assert meta["alpha"] == pytest.approx(2.0 - meta["dimension"])
    assert meta["outcome"] == "flipped" and meta["confidence"] == 0.95 and meta["dof"] == meta["points"] - 2
    assert f"D = {meta['dimension']:.4f}" in said
    # the table is the map's own pairs: recount them here
    t = np.load(str(flip_map) + ".npy")
    params = RunParams(**json.loads(Path(str(flip_map) + ".json").read_text())["params"])
    lags = boundary.geometric_lags(1, 128 // 16, 12)
    changed, pairs = boundary.pair_counts(boundary.outcome_classes(t, "flipped"), lags)
    assert [r["changed"] for r in meta["table"]] == changed.tolist()
    assert [r["pairs"] for r in meta["table"]] == pairs.tolist()
    assert [r["eps_theta1"] for r in meta["table"]] == pytest.approx((lags * pixel_size(params)[0]).tolist())
    assert all(r["in_fit"] and r["source"] == "grid" for r in meta["table"])
    assert meta["fit_range"]["eps_min"] == pytest.approx(pixel_size(params)[0])
    assert meta["map"]["params"]["res"] == 128 and meta["map"]["from"] == str(flip_map)
    img = cv2.imread(str(tmp_path / "dim.png"))
    assert img is not None and img.shape == (440, 640, 3)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dim.json", "dim.png"]


def test_computed_map_gives_the_saved_maps_estimate(flip_map, tmp_path):
    assert entry([*MAP, "--out", str(tmp_path / "c"), "--quiet"]) == 0
    assert entry(["--from", str(flip_map) + ".npy", "--out", str(tmp_path / "s"), "--quiet"]) == 0
    c, s = (json.loads((tmp_path / f"{n}.json").read_text()) for n in ("c", "s"))
    assert c["table"] == s["table"] and c["alpha"] == s["alpha"]
    assert c["map"]["computed"] is True


def test_bands_fit_range_and_fine_windows(flip_map, tmp_path):
    out = tmp_path / "fine"
    assert entry(["--from", str(flip_map), "--outcome", "bands", "--fine-windows", "4", "--fine-res", "16",
                  "--fine-ratio", "4", "--eps-max", "0.1", "--out", str(out), "--quiet", "--device", "cpu"]) == 0
    meta = json.loads((tmp_path / "fine.json").read_text())
    assert meta["outcome"] == "bands" and meta["fine_windows"]["windows"] == 4
    rows = meta["table"]
    window = [r for r in rows if r["source"] == "window"]
    pitch = pixel_size(RunParams(**meta["map"]["params"]))[0] / 4
    assert window and [r["eps"] for r in window] == pytest.approx([k * pitch for k in meta["fine_windows"]["lags"]])
    assert min(r["eps"] for r in window) < min(r["eps"] for r in rows if r["source"] == "grid")
    assert [r["eps"] for r in rows] == sorted(r["eps"] for r in rows)
    assert all(r["in_fit"] == (r["eps"] <= 0.1 and r["changed"] > 0) for r in rows)
    assert meta["fit_range"]["eps_max"] <= 0.1


@pytest.mark.parametrize("args,option", [
    (["--res", "64"], "--from"),  # the map's parameters come from its JSON
    (["--k-max", "128"], "--k-max"),
    (["--k-min", "0"], "--k-min"),
    (["--lags", "2"], "--lags"),
    (["--confidence", "1.5"], "--confidence"),
    (["--eps-min", "0.2", "--eps-max", "0.1"], "--eps-max"),
    (["--eps-min", "1.0"], "--eps-min"),  # no separation left in the range
    (["--eps-min", "-1"], "--eps-min"),
    (["--eps-max", "0"], "--eps-max"),
    (["--eps-max", "nan"], "--eps-max"),
    (["--seed", "-1"], "--seed"),
    (["--outcome", "colour"], "--outcome"),
    (["--fine-windows", "4", "--fine-res", "1024", "--fine-ratio", "2"], "--fine-res"),  # wider than the map
    (["--fine-windows", "-1"], "--fine-windows"),
    (["--fine-windows", "65536", "--fine-res", "1024"], "--fine-windows"),  # 2^36 starts
    (["--tile", "64"], "--from"),  # the map is already computed
])
def test_bad_analysis_options(flip_map, tmp_path, capsys, args, option):
    assert run(["--from", str(flip_map), "--out", str(tmp_path / "d"), "--quiet", *args]) == 2
    one_error_line(capsys, option)
    assert list(tmp_path.iterdir()) == []


def test_bad_maps_and_outputs(flip_map, tmp_path, capsys):
    base = ["--quiet"]
    assert entry(["--from", str(tmp_path / "nothing"), "--out", str(tmp_path / "d"), *base]) == 2
    assert "missing" in one_error_line(capsys, "--from")
    # the flip map's own prefix: OUT.json would replace the map's JSON
    assert entry(["--from", str(flip_map), "--out", str(flip_map), *base]) == 2
    one_error_line(capsys, "--out")
    assert entry(["--from", str(flip_map), "--out", str(tmp_path / "no" / "such" / "d"), *base]) == 2
    one_error_line(capsys, "--out")
    # a folder where OUT.png goes: refused before any work, and no OUT.json is written either
    (tmp_path / "d.png").mkdir()
    assert entry(["--from", str(flip_map), "--out", str(tmp_path / "d"), *base]) == 2
    one_error_line(capsys, "--out")
    assert not (tmp_path / "d.json").exists()
    t = np.load(str(flip_map) + ".npy")
    meta = json.loads(Path(str(flip_map) + ".json").read_text())
    cases = {
        "damaged": ("{not json", t),
        "other_kind": (json.dumps({**meta, "map": "ftle"}), t),
        "bad_params": (json.dumps({**meta, "params": {**meta["params"], "res": -1}}), t),
        "wrong_shape": (json.dumps(meta), t[:64]),
        "not_times": (json.dumps(meta), np.where(np.isnan(t), -3.0, t)),
        "no_boundary": (json.dumps(meta), np.full_like(t, np.nan)),  # nothing flips: no boundary at all
    }
    for name, (text, values) in cases.items():
        (tmp_path / f"{name}.json").write_text(text)
        np.save(tmp_path / f"{name}.npy", values)
        assert entry(["--from", str(tmp_path / name), "--out", str(tmp_path / f"out_{name}"), *base]) == 2, name
        line = one_error_line(capsys, "--from")
        assert ("same outcome" in line) == (name == "no_boundary"), line
        assert not list(tmp_path.glob(f"out_{name}*"))


def test_as_a_process_and_in_the_command_list(tmp_path):
    r = subprocess.run([sys.executable, "-m", "dpwarp", "dimension", "--from", str(tmp_path / "none"),
                        "--out", str(tmp_path / "d")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().startswith("dpwarp dimension: error: --from:") and len(r.stderr.strip().splitlines()) == 1
    r = subprocess.run([sys.executable, "-m", "dpwarp", "--help"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "dimension" in r.stdout and "uncertainty exponent" in r.stdout
