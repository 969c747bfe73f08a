"""``dpwarp bench``: ``--quick`` suites on the CPU write valid JSON (and PNG); every bad option,
output path in the way and full disk is one line; timing helpers; the CUDA C baseline's map.

No timing thresholds: the numbers are only checked to be there, finite and positive.
"""

import errno
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import warp as wp

from dpwarp.bench import timing
from dpwarp.kernels.options import cpu_lanes_setting

ROOT = Path(__file__).resolve().parents[1]


def bench(args, tmp_path, via="script"):
    cmd = [sys.executable, str(ROOT / "scripts" / "bench.py")] if via == "script" else [sys.executable, "-m", "dpwarp", "bench"]
    return subprocess.run([*cmd, *args], cwd=tmp_path, capture_output=True, text=True, timeout=600)


def test_quick_run_writes_json_and_png(tmp_path):
    r = bench(["--quick", "--device", "cpu", "--out", str(tmp_path / "q")], tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads((tmp_path / "q.json").read_text())
    assert rep["schema"] == "dpwarp-bench/2"
    assert rep["devices"] and rep["devices"][0].startswith("cpu")
    assert rep["versions"]["warp"] == wp.config.version
    assert rep["settings"]["cpu_lanes_setting"] == cpu_lanes_setting()  # the default suite's one lane, said
    impls = {r["impl"] for r in rep["records"]}
    assert {"dpwarp-kernel", "dpwarp-engine", "numpy"} <= impls
    assert {r["mode"] for r in rep["records"] if r["impl"] == "dpwarp-engine"} == {"fixed", "flip"}
    for rec in rep["records"]:
        assert math.isfinite(rec["steps_per_s"]) and rec["steps_per_s"] > 0
        assert len(rec["times_s"]) == rep["settings"]["repeats"] and rec["min_s"] <= rec["median_s"] <= rec["max_s"]
    numpy_rec = next(r for r in rep["records"] if r["impl"] == "numpy")
    assert numpy_rec["dpwarp_over_this"] > 0
    assert any(s["impl"] == "cuda-c" for s in rep["skipped"])  # asked for, cannot run here: said why
    assert not any(s.get("reason", "").startswith("failed") for s in rep["skipped"])  # no section broke
    assert {a["impl"] for a in rep["accuracy"]} >= {"dpwarp-kernel", "numpy"}
    assert sorted({s["res"] for s in rep["sweep"]}) == list(rep["settings"]["sweep_cpu"])
    assert all(c["load_s"] >= 0 for c in rep["compile"])
    assert rep["command"][:2] == ["dpwarp", "bench"]
    img = cv2.imread(str(tmp_path / "q.png"))
    assert img is not None and img.shape == (640, 1000, 3) and img.std() > 0
    assert r.stdout.splitlines()[0].startswith("impl")  # the table is printed last, on stdout
    assert any(line.startswith("numpy") for line in r.stdout.splitlines())
    assert all(line.startswith("dpwarp bench: ") for line in r.stderr.splitlines() if line.strip()
               and not line.startswith(("Module ", "Warp ")))  # the log names the command


def test_quick_kinds_suite_times_every_map_kind_against_the_flip_map(tmp_path):
    from dpwarp.kinds import MAP_KINDS
    from dpwarp.kinds.trust import VALUE_TRUST

    r = bench(["--suite", "kinds", "--quick", "--device", "cpu", "--out", str(tmp_path / "k")], tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    rows = json.loads((tmp_path / "k.json").read_text())["kinds"]
    trust_rows = [f"trust:{on}" for on in VALUE_TRUST]  # the trust map of each value map besides
    assert [k["case"] for k in rows] == list(MAP_KINDS) + trust_rows
    assert [k["kind"] for k in rows] == list(MAP_KINDS) + ["trust"] * len(trust_rows)
    assert [k["options"].get("trust_on") for k in rows[len(MAP_KINDS):]] == list(VALUE_TRUST)
    assert rows[0]["over_flip"] == 1.0
    for k in rows:
        assert math.isfinite(k["steps_per_s"]) and k["steps_per_s"] > 0 and k["over_flip"] > 0
        assert k["pendulum_steps"] > 0 and k["first_run_s"] > 0
    assert any(line.startswith("kind cpu") and "lyapunov" in line for line in r.stdout.splitlines())
    assert any(line.startswith("kind cpu") and "trust:megno" in line for line in r.stdout.splitlines())


def test_volume_rows_time_slabs_against_slices_alone():
    """The systems suite's volume row: the triple's volume in slabs and one slice at a time,
    the same bytes and the same pendulum-steps (float64: the volume tests' kernels)."""
    from dpwarp.bench.runner import Bench, Settings, table

    b = Bench(Settings.quick_settings(volume_precision="float64", volume_t_max=3.0, repeats=2))
    b.volume_rows("cpu")
    (v,) = b.volumes
    assert v["same_volume"] is True and v["slab_slices"] == 4 and v["res"] == 16
    assert v["slabs"]["pendulum_steps"] == v["alone"]["pendulum_steps"] > 0
    assert v["slabs_speedup"] > 0 and all(t > 0 for t in v["slabs"]["times_s"] + v["alone"]["times_s"])
    assert "volume cpu" in table({"records": [], "accuracy": [], "variants": [], "skipped": [], "volumes": [v]})


def test_quick_explore_suite_times_the_page_and_flipmap_on_the_same_pixels(tmp_path):
    """``--suite explore``: the explorer's whole plane, asked for as the page asks, until every tile
    is final, beside compute_map with flipmap's defaults; the same pixels, both times there."""
    r = bench(["--suite", "explore", "--quick", "--device", "cpu", "--out", str(tmp_path / "e")], tmp_path)
    assert r.returncode == 0, r.stderr
    rep = json.loads((tmp_path / "e.json").read_text())
    (row,) = rep["explore"]
    assert row["same_pixels"] is True and row["view_px"] == 64 and row["tile_px"] == 32
    assert row["explorer_median_s"] > 0 and row["flipmap_median_s"] > 0 and math.isfinite(row["explorer_over_flipmap"])
    assert row["repeats"][0]["requests"] >= 8  # every tile's coarse and full pass at least
    rep0 = row["repeats"][0]
    # CPU seconds: the workers' jobs are part of the process's time during the view; flipmap used some
    assert 0 < rep0["worker_cpu_s"] <= rep0["explorer_cpu_s"] * 1.01 and rep0["flipmap_cpu_s"] > 0
    assert row["explorer_cpu_over_flipmap"] > 0
    assert row["explorer_steps_over_flipmap"] == 1.0  # the coarse pictures are the full passes' own pixels
    assert "explore cpu" in r.stdout


def test_quick_adaptive_suite_finds_each_method_its_setting(tmp_path):
    """``--suite adaptive``: one row per method, each the cheapest setting that reached the
    target on the trusted pixels, with its rhs evaluations; JSON only (no chart to draw)."""
    r = bench(["--suite", "adaptive", "--quick", "--device", "cpu", "--methods", "rk4,dop853", "--out", str(tmp_path / "a")],
              tmp_path, via="module")
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads((tmp_path / "a.json").read_text())
    assert not (tmp_path / "a.png").exists() and not rep["records"] and not rep["skipped"]
    (run,) = rep["adaptive"]
    assert run["res"] == 16 and run["t_max"] == 5.0 and run["target"] == 1e-8 and 0 < run["trusted_pixels"] <= 256
    assert [row["method"] for row in run["rows"]] == ["rk4", "dop853"]
    for row in run["rows"]:
        assert row["reached"] and row["max_error"] <= 1e-8 and row["mismatches"] == 0
        assert row["rhs_evaluations"] >= row["pendulum_steps"] > 0 and row["wall_s"] > 0
    assert "| dop853 |" in r.stdout


def test_bad_option_is_one_error_line_and_no_output(tmp_path, capsys, monkeypatch):
    """One line and exit 2 for each bad option, nothing written: ``python -m dpwarp bench``
    once, then the same entry point in this process (a new interpreter per case would only
    repeat the start-up)."""
    from dpwarp.bench.cli import entry

    r = bench(["--quick", "--res", "3", "--out", str(tmp_path / "x")], tmp_path, via="module")
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and r.stderr.startswith("dpwarp bench: error: ")
    monkeypatch.chdir(tmp_path)
    for args, option in ((["--res", "3"], "--res"), (["--baselines", "fortran"], "--baselines"),
                         (["--device", "cuda:7"], "--device"), (["--suite", "adaptive", "--baselines", "numpy"], "--baselines"),
                         (["--target", "1e-6"], "--target"), (["--suite", "adaptive", "--methods", "euler"], "--methods"),
                         (["--suite", "adaptive", "--target", "nan"], "--target"), (["--suite", "adaptive", "--repeats", "3"], "--repeats"),
                         (["--suite", "driver"], "--suite"), (["--suite", "explore", "--res", "300"], "--res"),
                         (["--old-src", "."], "--old-src")):
        capsys.readouterr()
        try:
            rc = entry(["--quick", *args, "--out", str(tmp_path / "x")])
        except SystemExit as e:
            rc = e.code
        err = capsys.readouterr().err
        assert rc == 2, (args, err)
        assert err.strip().count("\n") == 0 and option in err and err.startswith("dpwarp bench: error: "), (args, err)
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("suite, in_the_way", [("main", "b.json"), ("main", "b.png"), ("adaptive", "b.json")])
def test_an_output_path_in_the_way_fails_before_any_work(tmp_path, suite, in_the_way):
    """A folder where OUT.json or OUT.png goes is refused at once, in one line: no kernel is
    built, no device listed, nothing measured (the log's first line would say which device)."""
    (tmp_path / in_the_way).mkdir()
    r = bench(["--suite", suite, "--quick", "--device", "cpu", "--out", str(tmp_path / "b")], tmp_path)
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0, r.stderr
    assert r.stderr.startswith("dpwarp bench: error: --out: ") and in_the_way in r.stderr and "folder" in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == [in_the_way]


def test_ctrl_c_is_one_line_without_a_resume_promise(tmp_path, capsys, monkeypatch):
    from dpwarp.bench import cli, runner

    def interrupted(self, devs):
        raise KeyboardInterrupt

    monkeypatch.setattr(runner.Bench, "run", interrupted)
    assert cli.entry(["--quick", "--device", "cpu", "--out", str(tmp_path / "b")]) == 130
    assert capsys.readouterr().err.strip() == "dpwarp bench: interrupted; no report was written"
    assert not list(tmp_path.iterdir())


def test_a_full_disk_is_one_line_without_a_resume_promise(tmp_path, capsys, monkeypatch):
    """ENOSPC while the report is written: one line, exit 1, nothing half-written, and no word of
    tiles or resuming (the benchmark keeps nothing to resume from)."""
    from dpwarp import output
    from dpwarp.bench import cli, runner

    monkeypatch.setattr(runner.Bench, "run", lambda self, devs: None)  # the measurements are not what is tested

    def enospc(self, name, data):
        raise OSError(errno.ENOSPC, "No space left on device", name)

    monkeypatch.setattr(output.OutputPlan, "write", enospc)
    (tmp_path / "b.json").write_text("{}")  # an earlier report survives
    assert cli.entry(["--quick", "--device", "cpu", "--out", str(tmp_path / "b")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("dpwarp bench: error: No space left on device")
    assert "b.json" in err and "tile" not in err and "resum" not in err
    assert (tmp_path / "b.json").read_text() == "{}" and sorted(p.name for p in tmp_path.iterdir()) == ["b.json"]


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


_HOST_SHIM = r"""
#include <cmath>
#define __device__
#define __global__
#define __forceinline__ inline
#define __restrict__
struct D3 { int x; };
static D3 blockIdx, blockDim, threadIdx;
using std::fabs;
using std::isfinite;
inline void sincosf(float x, float* s, float* c) { *s = std::sin(x); *c = std::cos(x); }
inline void sincos(double x, double* s, double* c) { *s = std::sin(x); *c = std::cos(x); }
"""


@pytest.mark.skipif(not shutil.which("g++"), reason="needs g++ to build the CUDA C baseline for the host")
@pytest.mark.skipif(not wp.is_cpu_available(), reason="compares with the flip map on Warp's CPU device")
@pytest.mark.parametrize("model", ["rod", "point"])
def test_cuda_c_flip_baseline_flips_where_dpwarp_does(model, tmp_path):
    """The hand-written CUDA C flip kernel (``rk4_flip``), built for the host with C++ shims for
    the CUDA keywords, flips the same starts at the same step as dpwarp's float64 flip map with
    the platform sin/cos: the benchmark's early-exit baseline computes the same map."""
    import ctypes

    from dpwarp.bench.cuda_source import cuda_source
    from dpwarp.grid import Tile
    from dpwarp.kernels.options import KernelOptions
    from dpwarp.kernels.models import MODELS
    from dpwarp.kernels.status import Status
    from dpwarp.map_jobs import FlipTile
    from dpwarp.params import RunParams

    src = _HOST_SHIM + cuda_source("float64").replace('extern "C" __global__', "static") + r"""
extern "C" void run_all(const real* y, const int* a, int* f, int n, int steps, real h,
                        real ca, real cb, real cc, real cd, real ce)
{
    blockDim.x = 1; threadIdx.x = 0;
    for (int i = 0; i < n; ++i) { blockIdx.x = i; rk4_flip(y, a, f, n, steps, h, ca, cb, cc, cd, ce); }
}
"""
    (tmp_path / "k.cpp").write_text(src)
    subprocess.run(["g++", "-O1", "-shared", "-fPIC", "-o", str(tmp_path / "k.so"), str(tmp_path / "k.cpp")], check=True)
    lib = ctypes.CDLL(str(tmp_path / "k.so"))
    lib.run_all.argtypes = [ctypes.c_void_p] * 3 + [ctypes.c_int] * 2 + [ctypes.c_double] * 6

    p = RunParams(model=model, res=32, t_max=15.0, dt=0.01, precision="float64")
    job = FlipTile(p, Tile(0, 0, 0, 32, 32), "cpu", KernelOptions(trig="native"))
    job.start()
    y0 = job.state.z.numpy().reshape(-1, 4).copy()  # (a CPU array's numpy() is a view: copy before stepping)
    active = (job.state.status.numpy().reshape(-1) == int(Status.ACTIVE)).astype(np.int32)
    while job.steps_done < job.n_total and job.step(job.n_total) > 0:
        pass
    status = job.state.status.numpy().reshape(-1)
    steps = job.state.steps.numpy().reshape(-1)
    out = np.zeros(len(y0), np.int32)
    lib.run_all(y0.ctypes.data, active.ctypes.data, out.ctypes.data, len(y0), p.n_steps, p.h,
                *MODELS[model].host_coefficients(*p.physical_constants()))
    flipped = status == int(Status.FLIPPED)
    assert flipped.sum() > 100
    np.testing.assert_array_equal(out > 0, flipped)
    np.testing.assert_array_equal(out[flipped], steps[flipped])
    assert (out[~flipped] == 0).all()
