"""The floors of ``tools/tail_bound.py`` on a map whose answer is known, and its measure → report round trip."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # the lab tools (tools/) are importable from the repository root
    sys.path.insert(0, str(ROOT))

from tools import tail_bound as tb  # noqa: E402

TOOL = [sys.executable, "-m", "tools.tail_bound"]  # run with cwd=ROOT

# a device whose pixels each run 1e3 steps/s until 100 are in flight, 1e5 steps/s in all beyond
OCCUPANCY = [dict(pixels=10, steps_per_s=1e4), dict(pixels=100, steps_per_s=1e5), dict(pixels=1000, steps_per_s=1e5)]


def test_floors_and_equal_pace_model_of_a_known_map():
    """1000 pixels of 10 steps and 10 of 1000 (and skipped starts, 0): work 2e4 / 1e5 = 0.2 s;
    critical path 1000 / 1e3 = 1 s; equal pace: 10 steps with 1010 running (0.101 s), then 990
    with 10 running at 1e4 (0.99 s)."""
    steps = np.zeros(1100, np.int32)
    steps[:1000] = 10
    steps[1000:1010] = 1000
    b = tb.bounds(steps, OCCUPANCY)
    assert b["pixels"] == 1010 and b["pixel_steps"] == 20000 and b["longest"] == 1000
    assert b["work_s"] == pytest.approx(0.2) and b["critical_s"] == pytest.approx(1.0)
    assert b["equal_pace_s"] == pytest.approx(0.101 + 0.99)
    assert b["equal_pace_s"] >= max(b["work_s"], b["critical_s"])


def test_measure_then_report_on_the_cpu(tmp_path):
    out = tmp_path / "tail"
    run = [*TOOL, "measure", "--device", "cpu", "--res", "16", "--t-max", "5", "--sizes", "16,8",
           "--out", str(out)]
    r = subprocess.run(run, capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-2000:]
    d = json.loads((out / "tail.json").read_text())
    assert [o["pixels"] for o in d["occupancy"]] == [256, 64] and d["maps"][0]["t_max"] == 5.0
    steps = np.load(out / "steps.npz")["t5"]
    assert steps.shape == (16, 16) and steps.sum() == d["maps"][0]["pendulum_steps"]
    r = subprocess.run([*TOOL, "report", str(out)], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 0 and "| 16², t_max 5 |" in r.stdout


def test_report_of_a_missing_folder_is_one_line(tmp_path):
    r = subprocess.run([*TOOL, "report", str(tmp_path / "none")], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 1 and r.stderr.strip().count("\n") == 0 and "tail_bound" in r.stderr
