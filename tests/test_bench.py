"""The benchmark: ``--quick`` runs on the CPU and writes valid JSON and PNG; op counts; input errors.

No timing thresholds: the numbers are only checked to be there, finite and positive.
"""

import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import warp as wp

from dpwarp.bench import timing
from dpwarp.bench.floor import count_step_ops
from dpwarp.kernels.flip import make_fixed_kernel
from dpwarp.kernels.integrators import INTEGRATORS
from dpwarp.kernels.models import MODELS

ROOT = Path(__file__).resolve().parents[1]


def bench(args, tmp_path):
    return subprocess.run([sys.executable, str(ROOT / "scripts" / "bench.py"), *args], cwd=tmp_path,
                          capture_output=True, text=True, timeout=600)


def test_quick_run_writes_json_and_png(tmp_path):
    r = bench(["--quick", "--device", "cpu", "--out", str(tmp_path / "q")], tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads((tmp_path / "q.json").read_text())
    assert rep["schema"] == "dpwarp-bench/1"
    assert rep["devices"] and rep["devices"][0].startswith("cpu")
    assert rep["versions"]["warp"] == wp.config.version
    impls = {r["impl"] for r in rep["records"]}
    assert {"dpwarp-kernel", "dpwarp-engine", "numpy"} <= impls
    assert {r["mode"] for r in rep["records"] if r["impl"] == "dpwarp-engine"} == {"fixed", "flip"}
    for rec in rep["records"]:
        assert math.isfinite(rec["steps_per_s"]) and rec["steps_per_s"] > 0
        assert len(rec["times_s"]) == rep["settings"]["repeats"] and rec["min_s"] <= rec["median_s"] <= rec["max_s"]
    numpy_rec = next(r for r in rep["records"] if r["impl"] == "numpy")
    assert numpy_rec["dpwarp_over_this"] > 0
    assert any(s["impl"] == "cuda-c" for s in rep["skipped"])  # asked for, cannot run here: said why
    assert {a["impl"] for a in rep["accuracy"]} >= {"dpwarp-kernel", "numpy"}
    fl = rep["floor"][0]
    assert fl["ops_per_step"]["div"] == 4 and fl["peaks"]["flops"] > 0 and 0 < fl["achieved"]
    assert sorted({s["res"] for s in rep["sweep"]}) == list(rep["settings"]["sweep_cpu"])
    assert all(c["load_s"] >= 0 for c in rep["compile"])
    img = cv2.imread(str(tmp_path / "q.png"))
    assert img is not None and img.shape == (640, 1000, 3) and img.std() > 0
    assert r.stdout.splitlines()[0].startswith("impl")  # the table is printed last, on stdout
    assert any(line.startswith("numpy") for line in r.stdout.splitlines())


def test_quick_driver_suite_measures_every_map_and_refill(tmp_path):
    """``--suite driver``: every map kind's rate and the refill rows; the lane-step count the
    kernel reports is at least the useful steps (fraction in (0, 1]) and refill does not lower it."""
    r = bench(["--quick", "--suite", "driver", "--device", "cpu", "--out", str(tmp_path / "d")], tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads((tmp_path / "d.json").read_text())
    assert {m["kind"] for m in rep["driver_maps"]} == {"flip", "ftle", "horizon", "energy", "trust"}
    assert all(m["steps_per_s"] > 0 for m in rep["driver_maps"])
    rows = {row["refill"]: row for row in rep["driver_refill"]}
    assert set(rows) == {False, True}
    for row in rows.values():
        assert 0 < row["useful_lane_fraction"] <= 1 and row["effective_steps_per_s"] > 0 and row["fixed_steps_per_s"] > 0
    assert rows[True]["useful_lane_fraction"] >= rows[False]["useful_lane_fraction"]
    assert rows[True]["pendulum_steps"] == rows[False]["pendulum_steps"]  # the same map, the same work


def test_bad_option_is_one_error_line_and_no_output(tmp_path):
    r = bench(["--quick", "--res", "3", "--out", str(tmp_path / "x")], tmp_path)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "--res" in r.stderr
    assert not list(tmp_path.iterdir())
    r = bench(["--quick", "--baselines", "fortran", "--out", str(tmp_path / "x")], tmp_path)
    assert r.returncode == 2 and "--baselines" in r.stderr and "fortran" in r.stderr
    r = bench(["--quick", "--device", "cuda:7", "--out", str(tmp_path / "x")], tmp_path)
    assert r.returncode == 2 and "--device" in r.stderr
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("integrator, div, sincos", [("rk4", 4, 8), ("dopri5", 6, 12), ("gauss4", 21, 42)])
def test_operations_are_counted_from_the_generated_kernel(integrator, div, sincos):
    """One division and two sincos per right-hand side evaluation (gauss4: 1 + 2 × 10 sweeps)."""
    counts = {}
    for trig in ("native", "poly"):  # each CPU module holds only the trig it was built with
        k = make_fixed_kernel(MODELS["rod"], INTEGRATORS[integrator], wp.float32, trig=trig)
        k.module.load(wp.get_device("cpu"))
        counts[trig] = count_step_ops(k, trig)
    native = counts["native"]
    assert native["div"] == div and native["sincos"] == sincos and native["flops"] > 20 * div
    poly = counts["poly"]  # the polynomial sin/cos are plain arithmetic: more flops, no sincos
    assert poly["div"] == div and poly["sincos"] == 0 and poly["flops"] > native["flops"]


def test_stats_and_calibration():
    s = timing.stats([3.0, 1.0, 2.0, 4.0])
    assert s["median_s"] == 2.5 and s["min_s"] == 1.0 and s["max_s"] == 4.0 and s["spread"] == pytest.approx(1.2)
    calls = []

    def run(n):
        calls.append(n)
        x = np.zeros(1000)
        for _ in range(n):
            x += 1.0

    n = timing.calibrate(run, target_s=0.05, start=2)
    assert n > calls[0] and calls == sorted(calls)
