"""The lab tools of tools/lab/: the driver rows, the arithmetic floor and its evidence counted from code.

No timing thresholds: the numbers are only checked to be there, finite and positive.
"""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import warp as wp

from dpwarp.kernels.fixed import make_fixed_kernel
from dpwarp.kernels.solvers import SOLVERS
from dpwarp.kernels.models import MODELS

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # the lab tools (tools/) are importable from the repository root
    sys.path.insert(0, str(ROOT))

from tools.lab import floor, objcode  # noqa: E402
from tools.lab.floor import count_step_ops  # noqa: E402


def lab(module, args, tmp_path):
    return subprocess.run([sys.executable, "-m", module, *args], cwd=ROOT, capture_output=True, text=True, timeout=600)


@pytest.mark.matrix  # builds the product's SIMD lane kernels: minutes on an empty kernel cache
def test_quick_driver_rows_measure_every_map_and_refill(tmp_path):
    """Every map kind's rate and the refill rows; the lane-step count the kernel reports is at
    least the useful steps (fraction in (0, 1]) and refill does not lower it."""
    r = lab("tools.lab.driver", ["--quick", "--device", "cpu", "--out", str(tmp_path / "d")], tmp_path)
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
    assert rep["schema"] == "dpwarp-lab-driver/1" and not rep["skipped"]
    assert any(line.startswith("refill on ") for line in r.stdout.splitlines())


def test_driver_rows_bad_input_is_one_line(tmp_path):
    r = lab("tools.lab.driver", ["--old-src", str(tmp_path), "--out", str(tmp_path / "d")], tmp_path)
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "--old-src" in r.stderr
    (tmp_path / "d.json").mkdir()
    r = lab("tools.lab.driver", ["--quick", "--device", "cpu", "--out", str(tmp_path / "d")], tmp_path)
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "d.json" in r.stderr and "folder" in r.stderr


def test_occupancy_rows_rate_the_fixed_kernel_by_pixels_in_flight():
    """The fixed-length rate per tile size, each against the best (the driver suite runs them on CUDA)."""
    from tools.lab.driver_rows import occupancy_rows

    lines = []
    rows = occupancy_rows("cpu", (16, 8), 1, lines.append, t_max=1.0)
    assert [r["pixels"] for r in rows] == [256, 64] and len(lines) == 2
    assert all(r["steps_per_s"] > 0 and 0 < r["of_best"] <= 1 for r in rows)
    assert max(r["of_best"] for r in rows) == 1.0


def test_register_rows_time_the_flip_map_under_each_cap():
    """One row per (case, cap), the same map under every cap (CPU kernels ignore the cap)."""
    from tools.lab.driver_rows import register_rows

    lines = []
    rows = register_rows("cpu", 16, [("flip", "float32", 2.0)], [0, 64], 1, lines.append)
    assert [r["cuda_registers"] for r in rows] == [0, 64] and len(lines) == 2
    assert all(r["same_map"] and r["wall_s"] > 0 and r["pendulum_steps"] > 0 for r in rows)
    assert rows[0]["pendulum_steps"] == rows[1]["pendulum_steps"]


@pytest.mark.matrix  # builds the product's SIMD lane kernels: minutes on an empty kernel cache
def test_floor_tool_on_the_cpu(tmp_path):
    """Peaks with their factors, the operation count and the kernel's fraction of the floor, one
    record per precision; on an x86-64 CPU with objdump the count-based check holds."""
    out = tmp_path / "floor.json"
    r = lab("tools.lab.floor", ["--device", "cpu", "--precision", "float32", "--res", "32", "--repeats", "2", "--quick",
                                "--json", str(out)], tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    (fl,) = json.loads(out.read_text())
    assert fl["ops_per_step"]["div"] == 4 and fl["peaks"]["flops"] > 0 and 0 < fl["achieved"]
    assert math.isfinite(fl["measured_steps_per_s"]) and fl["measured_steps_per_s"] > 0
    th = fl["peaks"]["theoretical"]
    assert th["flops"] == pytest.approx(th["cores"] * th["fma_ports"] * th["lanes"] * 2 * th["clock_hz"])
    assert set(th["sources"]) == {"cores", "fma_ports", "lanes", "clock_hz"}
    assert fl["flops_rate"] >= max(fl["peaks"]["flops"], th["flops"])
    if objcode.disassembler():
        assert fl["code_check"]["ok"] and fl["kernel_code"]["arith"] > 0
    lines = r.stdout.splitlines()
    assert lines[0].startswith("peak  cpu") and "theoretical" in lines[0] and lines[1].startswith("floor cpu")


@pytest.mark.parametrize("integrator, div, sincos", [("rk4", 4, 8), ("dopri5", 6, 12), ("gauss4", 21, 42)])
def test_operations_are_counted_from_the_generated_kernel(integrator, div, sincos):
    """One division and two sincos per right-hand side evaluation (gauss4: 1 + 2 × 10 sweeps)."""
    counts = {}
    for trig in ("native", "poly"):  # each CPU module holds only the trig it was built with
        k = make_fixed_kernel(MODELS["rod"], SOLVERS[integrator], wp.float32, trig=trig)
        k.module.load(wp.get_device("cpu"))
        counts[trig] = count_step_ops(k, trig)
    native = counts["native"]
    assert native["div"] == div and native["sincos"] == sincos and native["flops"] > 20 * div
    poly = counts["poly"]  # the polynomial sin/cos are plain arithmetic: more flops, no sincos
    assert poly["div"] == div and poly["sincos"] == 0 and poly["flops"] > native["flops"]


# ---------------------------------------------------------------- the floor's evidence, counted from code

_DUMP = """
0000000000000000 <_ZL5chainsi>:
   0:\tvxorps %xmm0,%xmm0,%xmm0
  10:\tvfmadd213ps %zmm13,%zmm0,%zmm12
  16:\tvfmadd231pd %ymm1,%ymm2,%ymm3
  1c:\tvaddss %xmm1,%xmm2,%xmm3
  20:\tvmulpd 0x40(%rax),%xmm1,%xmm2
  24:\tvblendmps %zmm1,%zmm2,%zmm3{%k1}
  2a:\tvdivps %zmm1,%zmm2,%zmm3
  30:\tdec    %edx
  32:\tjne    10 <_ZL5chainsi+0x10>
  34:\tvaddps %zmm1,%zmm2,%zmm3
  3a:\tjmp    0 <_ZL5chainsi>
  3c:\tret
"""


def test_object_code_counter_on_a_known_listing(monkeypatch):
    """Widths from the registers (zmm 512, ymm 256, xmm 128, ss/sd one lane), FMA = 2 flops a
    lane, selects not arithmetic, the innermost loop only (the jmp loop encloses it)."""
    monkeypatch.setattr(objcode, "_objdump_text", lambda path: _DUMP)
    loop = objcode.hot_loop(objcode.disassemble("x.o"))
    assert loop["instructions"] == 8 and loop["arith"] == 5 and loop["fma"] == 2 and loop["fma_destinations"] == 2
    assert loop["by_kind_lanes"] == {"add": {1: 1}, "div": {16: 1}, "fma": {4: 1, 16: 1}, "mul": {2: 1}}
    assert loop["widths_bits"] == {32: 1, 128: 1, 256: 1, 512: 2}
    assert loop["flop_capacity"] == 32 + 8 + 1 + 2 + 16 and loop["max_lanes"] == 16


needs_x86_objdump = pytest.mark.skipif(not (objcode.disassembler() and floor.simd_bits() >= 256),
                                       reason="needs objdump and an x86-64 CPU with AVX")


@needs_x86_objdump
@pytest.mark.parametrize("scalar", [wp.float32, wp.float64])
def test_cpu_peak_loop_is_all_fma_at_full_width(scalar):
    """The peak the floor divides by is the machine's: its loop is nothing but FMAs of the
    widest register (counted in the object file), one dependent chain for the clock."""
    bits = floor.simd_bits()
    kerns = floor._cpu_peak_kernels(scalar, bits)
    fma, per_pass = kerns["flops"]
    fma.module.load(wp.get_device("cpu"))
    loop = objcode.kernel_hot_loop(fma)
    lanes = bits // (8 * wp.types.type_size_in_bytes(scalar))
    assert loop["by_kind_lanes"] == {"fma": {lanes: loop["fma"]}} and loop["widths_bits"] == {bits: loop["fma"]}
    assert loop["fma"] % floor.CPU_CHAINS == 0 and loop["flop_capacity"] == per_pass * loop["fma"] // floor.CPU_CHAINS
    assert loop["fma_destinations"] == floor.CPU_CHAINS  # independent chains
    clock = kerns["clock"][0]
    clock.module.load(wp.get_device("cpu"))
    cl = objcode.kernel_hot_loop(clock)  # clang may unroll the loop: whole passes, one chain
    assert set(cl["by_kind_lanes"]) == {"fma"} and cl["fma"] % floor.CLOCK_CHAIN == 0 and cl["fma_destinations"] == 1
    assert cl["by_kind_lanes"]["fma"] == {1: cl["fma"]}
    th = floor.theoretical_cpu_peak(scalar, 3.0e9, bits, 2)
    assert th["flops"] == 2 * floor.FMA_PORTS * lanes * 2 * 3.0e9 and th["lanes"] == lanes


@needs_x86_objdump
@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_floor_cannot_be_beaten(precision):
    """Count-based, load-independent: the flops counted per step of the default rk4 lane
    kernel, spread over the arithmetic instructions of its compiled hot loop, stay below what
    one instruction of the peak loop does, so floor ≤ time and achieved ≤ 100 %."""
    from dpwarp.flipmap import SCALARS

    k = make_fixed_kernel(MODELS["rod"], SOLVERS["rk4"], SCALARS[precision])
    k.module.load(wp.get_device("cpu"))
    ops = count_step_ops(k, "poly")
    loop = objcode.kernel_hot_loop(k)
    peak = floor._cpu_peak_kernels(SCALARS[precision], floor.simd_bits())["flops"][0]
    peak.module.load(wp.get_device("cpu"))
    chk = floor.code_check(loop, ops["flops"], floor.kernel_lanes(precision), objcode.kernel_hot_loop(peak))
    assert chk["ok"], chk
    assert chk["lane_loop_flop_capacity_per_step"] >= 0.95 * ops["flops"]  # the count is what the code does
    fl = floor.floor(ops, {"flops": 1e9, "theoretical_flops": 2e9, "div": 1e9, "sincos": 1e9})
    assert fl["flops_rate"] == 2e9 and fl["seconds_per_step"] == max(fl["parts_s"].values()) <= fl["serial_seconds_per_step"]
