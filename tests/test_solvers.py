"""The one solver registry: every solver is a value that follows the protocol of
:class:`dpwarp.kernels.solvers.Solver`, its step controller a value too; the driver asks the
solver, not its class; every tool offers every solver (or refuses one with a single line
where it cannot apply)."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import warp as wp

from dpwarp.kernels.driver import SolverHooks
from dpwarp.kernels.embedded import DOP853_TABLEAU, DOPRI54_TABLEAU, StepControl, StepController
from dpwarp.kernels.integrators import GAUSS4_TABLEAU, RK4_TABLEAU
from dpwarp.kernels.models import coefficient_rhs
from dpwarp.kernels.solvers import CONSTANT, EMBEDDED, SOLVERS, ExplicitRK, GaussLegendre, Solver
from dpwarp.params import ParamError, RunParams

ROOT = Path(__file__).resolve().parents[1]
NAMES = ("rk4", "dopri5", "gauss4", "dopri54", "dop853")


def test_the_registry_holds_every_solver_and_is_read_only():
    assert tuple(SOLVERS) == NAMES
    assert {k for k, s in SOLVERS.items() if s.adaptive} == {"dopri54", "dop853"}
    assert dict(EMBEDDED) == {k: s for k, s in SOLVERS.items() if s.adaptive}
    for view in (SOLVERS, EMBEDDED):
        with pytest.raises(TypeError):
            view["euler"] = SOLVERS["rk4"]
    import dpwarp

    assert dpwarp.SOLVERS is SOLVERS and dpwarp.INTEGRATORS is SOLVERS


@pytest.mark.parametrize("name", NAMES)
def test_each_solver_follows_the_protocol(name):
    s = SOLVERS[name]
    assert isinstance(s, Solver) and s.name == name and s.description
    assert isinstance(s.order, int) and s.order >= 4
    assert isinstance(s.rhs_evaluations, int) and s.rhs_evaluations >= 4
    assert s.adaptive is s.controller.adaptive
    for scalar in (wp.float32, wp.float64):
        lanes = s.cpu_lanes(scalar)
        assert isinstance(lanes, int) and 1 <= lanes <= 64
    assert s.cuda_registers is None or 24 <= s.cuda_registers <= 255
    hash(s)  # kernel caches key on solvers
    rhs = coefficient_rhs("native")
    adaptive_builders = (lambda: s.build_attempt(rhs), lambda: s.build_dense(rhs), lambda: s.build_initial_step(rhs),
                         lambda: s.control(1e-8, 1e-10, 0.0, 1.0), lambda: s.dense_rows, lambda: s.event_evaluations)
    if s.adaptive:
        with pytest.raises(ValueError, match="adaptive steps"):
            s.build(rhs)
        for b in adaptive_builders:
            assert b() is not None
        ctl = s.control(1e-8, 1e-10, 0.0, 1.0)
        assert isinstance(ctl, StepControl.cls) and (ctl.rtol, ctl.atol, ctl.h_max) == (1e-8, 1e-10, 1.0)
        assert ctl.alpha == pytest.approx(1.0 / (s.tableau.error_order + 1) - 0.75 * s.controller.beta)
        assert s.dense_rows == len(s.tableau.dense_rows) and s.cuda_registers is None
        with pytest.raises(ValueError, match="adaptive"):
            s.control(1e-8, 1e-10, 0.0, 1.0, CONSTANT)
    else:
        assert isinstance(s.build(rhs), wp.Function)
        assert isinstance(s.build_tangent(coefficient_rhs("native")), wp.Function)
        for b in adaptive_builders:
            with pytest.raises(ValueError, match="constant steps"):
                b()


def test_fixed_step_dopri5_is_the_dopri54_tableau_at_constant_step():
    dopri5, dopri54 = SOLVERS["dopri5"], SOLVERS["dopri54"]
    assert dopri5.tableau is dopri54.tableau is DOPRI54_TABLEAU
    assert dopri5.controller is CONSTANT and isinstance(dopri54.controller, StepController)
    assert (dopri5.rhs_evaluations, dopri54.rhs_evaluations) == (6, 6)
    assert (dopri5.cpu_lanes(wp.float32), dopri54.cpu_lanes(wp.float32)) == (16, 8)


def test_controllers_and_solvers_are_validated_values():
    assert CONSTANT.adaptive is False and StepController().adaptive is True
    with pytest.raises(ValueError, match="embedded pair"):
        ExplicitRK("rk4x", RK4_TABLEAU, StepController())
    with pytest.raises(ValueError, match="constant steps only"):
        GaussLegendre("g", GAUSS4_TABLEAU, 10, "", StepController())
    with pytest.raises(TypeError, match="controller must be"):
        ExplicitRK("rk4x", RK4_TABLEAU, "a description where the controller goes")
    with pytest.raises(ValueError, match="explicit tableau"):
        ExplicitRK("g", GAUSS4_TABLEAU)
    with pytest.raises(ValueError, match="h_min"):
        SOLVERS["dop853"].control(1e-8, 1e-10, 2.0, 1.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        SOLVERS["rk4"].controller = StepController()


def test_the_driver_asks_the_solver():
    """A new solver value works through the driver without the driver knowing its class:
    dop853's tableau at constant step gets a step, the same tableau with the PI controller
    an attempt and a dense output."""
    fixed = ExplicitRK("dop853-fixed", DOP853_TABLEAU, CONSTANT)
    h = SolverHooks.of(fixed, "plain", "native")
    assert h.step is not None and h.attempt is None
    assert fixed.rhs_evaluations == 12 and fixed.cuda_registers == 128
    h = SolverHooks.of(SOLVERS["dop853"], "twin", "native")
    assert h.step is None and h.attempt is not None and h.dense is not None
    assert (h.attempt_rhs, h.event_rhs, h.dense_rows) == (24, 30, len(DOP853_TABLEAU.dense_rows))


def test_run_params_name_their_solver():
    assert RunParams(integrator="dopri5").solver is SOLVERS["dopri5"]
    with pytest.raises(ParamError, match="integrator"):
        RunParams(integrator="euler")


def test_integrate_refuses_an_adaptive_solver_in_one_line():
    from dpwarp.trajectory import integrate

    with pytest.raises(ParamError, match="integrate_adaptive") as e:
        integrate("rod", [(1.0, 1.0, 0.0, 0.0)], 1.0, 0.1, integrator="dopri54")
    assert "\n" not in str(e.value)


# ---- every tool offers every solver ---------------------------------------------------------

def _one_line_refusal(r, option):
    err = r.stderr.strip()
    assert r.returncode == 2 and err.count("\n") == 0 and option in err and "Traceback" not in err, r.stderr


def test_flipmap_cli_takes_an_adaptive_solver(tmp_path):
    out = tmp_path / "m"
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "flipmap.py"), "--res", "4", "--t-max", "2",
                        "--integrator", "dopri54", "--device", "cpu", "--out", str(out), "--quiet"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    meta = json.loads((tmp_path / "m.json").read_text())
    assert meta["params"]["integrator"] == "dopri54" and meta["adaptive"]["accepted_steps"] > 0


def test_atlas_cli_sweeps_across_constant_and_adaptive_solvers(tmp_path):
    from dpwarp.cli.atlas import entry

    out = tmp_path / "a"
    assert entry(["--map", "flip", "--sweep", "integrator=dopri5,dop853", "--res", "4", "--t-max", "2", "--dt", "0.05",
                  "--device", "cpu", "--quiet", "--out", str(out)]) == 0
    meta = json.loads((tmp_path / "a.atlas" / "atlas.json").read_text())
    panels = [json.loads((tmp_path / "a.atlas" / f"{p['file']}.json").read_text()) for p in meta["panels"]]
    assert [p["params"]["integrator"] for p in panels] == ["dopri5", "dop853"]


def test_explorer_offers_every_solver_and_serves_an_adaptive_tile_and_trajectory():
    pytest.importorskip("aiohttp")
    import urllib.request

    from dpwarp.explore.server import Explorer, ServerThread
    from dpwarp.explore.view import Limits
    from dpwarp.trajectory import integrate

    st = ServerThread(Explorer(Limits(tile_px=16, max_res=64, max_queue=8), device="cpu"))
    try:
        def get(path):
            with urllib.request.urlopen(st.url + path, timeout=300) as r:
                return r.status, r.read()

        cat = json.loads(get("api/config")[1])["integrators"]
        assert list(cat) == list(NAMES)
        assert {k for k, v in cat.items() if v["adaptive"]} == {"dopri54", "dop853"}
        q = "t_max=2&dt=0.01&integrator=dop853"
        status, png = get(f"tile/2/1/1.png?{q}&res=16")
        assert status == 200 and png.startswith(b"\x89PNG")
        status, body = get(f"api/trajectory?{q}&theta1=1.0&theta2=2.0")
        tr = json.loads(body)
        a = np.array(tr["a"])
        assert status == 200 and len(tr["t"]) == len(a) > 10 and tr["t"][-1] == pytest.approx(2.0)
        # the adaptive trajectory (rtol 1e-8) against a fine constant step
        ref = integrate("rod", a[:1], 2.0, 1e-3, RunParams(model="rod").physical_constants())
        np.testing.assert_allclose(a[-1], ref[0], atol=1e-6)
    finally:
        st.stop()
    js = (ROOT / "dpwarp" / "explore" / "static" / "app.js").read_text()
    assert "fill('integrator', Object.keys(cfg.integrators)" in js  # the page lists the catalogue's solvers


@pytest.mark.parametrize("mode", ["grid", "arms"])
def test_animate_refuses_an_adaptive_solver_where_frames_need_constant_steps(tmp_path, mode):
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "animate.py"), "--mode", mode, "--res", "16",
                        "--t-max", "1", "--integrator", "dop853", "--device", "cpu", "--quiet",
                        "--out", str(tmp_path / "v.mp4")], capture_output=True, text=True, timeout=300)
    _one_line_refusal(r, "--integrator")
    assert "--mode flip" in r.stderr and not list(tmp_path.iterdir())


def test_animate_flip_video_takes_an_adaptive_solver(tmp_path):
    from dpwarp.cli.animate import main

    out = tmp_path / "v.webm"
    assert main(["--mode", "flip", "--res", "8", "--t-max", "2", "--fps", "4", "--seconds", "1", "--integrator",
                 "dopri54", "--device", "cpu", "--quiet", "--out", str(out)]) == 0
    meta = json.loads((tmp_path / "v.webm.json").read_text())
    assert meta["params"]["integrator"] == "dopri54" and out.stat().st_size > 0


def test_bench_adaptive_suite_takes_every_solver(tmp_path):
    from dpwarp.bench.cli import build_parser, settings_from_args

    a = build_parser().parse_args(["--suite", "adaptive", "--methods", ",".join(NAMES)])
    assert settings_from_args(a).adaptive_methods == NAMES
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "bench.py"), "--suite", "adaptive", "--quick", "--device",
                        "cpu", "--methods", "dopri5,dopri54", "--out", str(tmp_path / "a")],
                       cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    (run,) = json.loads((tmp_path / "a.json").read_text())["adaptive"]
    assert [row["method"] for row in run["rows"]] == ["dopri5", "dopri54"]
    fixed, pair = run["rows"]
    assert fixed["setting"].startswith("dt=") and pair["setting"].startswith("rtol=")
    assert fixed["reached"] and pair["reached"]
    assert fixed["rhs_evaluations"] == 6 * fixed["pendulum_steps"] and fixed["rejected_steps"] == 0
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "bench.py"), "--suite", "adaptive", "--methods", "rk4,euler",
                        "--out", str(tmp_path / "b")], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    _one_line_refusal(r, "--methods")


def test_bench_counts_a_constant_step_solvers_rhs_evaluations():
    from dpwarp.bench.adaptive import _run

    r, rhs = _run(RunParams(res=4, t_max=1.0, integrator="dopri5"), "cpu")
    assert r.pendulum_steps > 0 and rhs == 6 * r.pendulum_steps
    r, rhs = _run(RunParams(res=4, t_max=1.0, integrator="dopri54"), "cpu")
    assert rhs == r.rhs_evaluations >= 6 * r.pendulum_steps
