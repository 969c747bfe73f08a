"""Array-in, array-out physics: derivatives, energies and trajectories of many pendulums.

States are NumPy arrays of shape (N, 4) holding ``(θ1, θ2, ω1, ω2)`` in radians and
radians per time unit.  ``constants`` is ``(m1, m2, l1, l2, g)`` in the units of
the integration (see :meth:`dpwarp.params.RunParams.physical_constants`), each a finite
number > 0.  Results come back as float64 arrays whatever the precision used on the device.
A bad argument raises :class:`~dpwarp.params.ParamError` naming it.
"""

from __future__ import annotations

import math
import numbers

import numpy as np
import warp as wp

from . import devices
from .kernels.ensemble import make_advance_kernel, make_energy_kernel, make_rhs_kernel
from .kernels.models import MODELS, PendulumParams
from .kernels.solvers import SOLVERS
from .map_jobs import SCALARS
from .params import MAX_STEPS, ParamError, check_coefficients, integration_masses

#: most steps one launch takes: the kernel's step count is an int32
MAX_LAUNCH_STEPS = 2**31 - 1
DEFAULT_CONSTANTS = (1.0, 1.0, 1.0, 1.0, 9.81)
_CONSTANT_NAMES = ("m1", "m2", "l1", "l2", "g")


def _error(argument: str, message: str) -> ParamError:
    return ParamError(argument, message, argument=argument)


def _real(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def _constants(constants) -> tuple[float, ...]:
    """``constants`` as five finite floats > 0 (raises ParamError naming ``constants``)."""
    try:
        values = tuple(constants)
    except TypeError:
        raise _error("constants", f"expected (m1, m2, l1, l2, g), got {constants!r}") from None
    if len(values) != 5:
        raise _error("constants", f"expected 5 numbers (m1, m2, l1, l2, g), got {len(values)}: {values!r}")
    out = []
    for name, v in zip(_CONSTANT_NAMES, values):
        if not _real(v) or not math.isfinite(float(v)) or not float(v) > 0:
            raise _error("constants", f"{name} must be a finite number > 0, got {v!r}")
        if float(v) < np.finfo(np.float64).tiny:
            raise _error("constants", f"{name} = {float(v):.3g} is below the smallest normal float64")
        out.append(float(v))
    return tuple(out)


def _params(model: str, constants, precision: str, rescale: bool = True) -> PendulumParams:
    """The device struct of ``constants``.  ``rescale``: the masses of
    :func:`dpwarp.params.integration_masses` (as given, or (1, m2/m1) for huge or tiny ones:
    the same motion, with the coefficients' products in range), then the coefficients
    checked; energies keep the given masses."""
    m1, m2, l1, l2, g = _constants(constants)
    if rescale:
        m1, m2 = integration_masses(m1, m2)
        why = check_coefficients(model, precision, (m1, m2, l1, l2, g))
        if why is not None:
            raise _error("constants", f"the equations' coefficients of {tuple(constants)!r} {why}")
    p = PendulumParams()
    p.m1, p.m2, p.l1, p.l2, p.g = m1, m2, l1, l2, g
    return p


def _states(y, scalar, device, argument: str = "y"):
    try:
        y = np.atleast_2d(np.asarray(y, dtype=np.float64))
    except (TypeError, ValueError) as e:
        raise _error(argument, f"expected an (N, 4) array of numbers ({e})") from None
    if y.ndim != 2 or y.shape[1] != 4:
        raise _error(argument, f"states must have shape (N, 4), got {y.shape}")
    vec = wp.types.vector(4, scalar)
    return wp.array(y.astype(np.float32 if scalar is wp.float32 else np.float64), dtype=vec, device=device)


def derivatives(model: str, y, constants=DEFAULT_CONSTANTS, precision="float64", device="cpu") -> np.ndarray:
    """``dy/dt`` (N, 4) of states ``y`` (N, 4) for ``model`` (``point`` or ``rod``)."""
    devices.init()
    _check_names(model, precision=precision)
    p = _params(model, constants, precision)
    scalar = SCALARS[precision]
    ys = _states(y, scalar, device)
    out = wp.empty_like(ys)
    wp.launch(make_rhs_kernel(MODELS[model], scalar), dim=ys.shape[0], inputs=[p, ys], outputs=[out], device=device)
    return out.numpy().astype(np.float64)


def energies(model: str, y, constants=DEFAULT_CONSTANTS, precision="float64", device="cpu") -> np.ndarray:
    """Total energy T + V (N,) of states ``y`` (N, 4); zero of V at the pivot."""
    devices.init()
    _check_names(model, precision=precision)
    p = _params(model, constants, precision, rescale=False)  # energies in the given masses' unit
    scalar = SCALARS[precision]
    ys = _states(y, scalar, device)
    out = wp.empty(ys.shape[0], dtype=scalar, device=device)
    wp.launch(make_energy_kernel(MODELS[model], scalar), dim=ys.shape[0], inputs=[p, ys], outputs=[out], device=device)
    return out.numpy().astype(np.float64)


def integrate(
    model: str,
    y0,
    t: float,
    dt: float,
    constants=DEFAULT_CONSTANTS,
    integrator: str = "rk4",
    precision: str = "float64",
    device: str = "cpu",
) -> np.ndarray:
    """States (N, 4) after time ``t`` from ``y0`` (N, 4), in equal steps no longer than ``dt``
    (any number of them: runs beyond 2³¹ − 1 steps are split into several launches) of a
    constant-step solver (an adaptive one is refused: :func:`integrate_adaptive` runs it)."""
    devices.init()
    _check_names(model, integrator, precision)
    if SOLVERS[integrator].adaptive:
        fixed = ", ".join(k for k, v in SOLVERS.items() if not v.adaptive)
        raise _error("integrator", f"{integrator} takes adaptive steps, not steps of dt: use integrate_adaptive, "
                     f"or one of {fixed}")
    for name, v in (("t", t), ("dt", dt)):
        if not _real(v) or not math.isfinite(v):
            raise _error(name, f"expected a finite number, got {v!r}")
    if not t >= 0:
        raise _error("t", f"must be >= 0, got {t!r}")
    if not dt > 0:
        raise _error("dt", f"must be > 0, got {dt!r}")
    if t / dt > MAX_STEPS:
        raise _error("dt", f"t / dt = {t / dt:.3g} steps is beyond {MAX_STEPS:.3g}; raise dt or lower t")
    n = math.ceil(t / dt - 1e-9) if t > 0 else 0
    p = _params(model, constants, precision)
    scalar = SCALARS[precision]
    ys = _states(y0, scalar, device, "y0")
    if n:
        h = scalar(t / n)
        kernel = make_advance_kernel(MODELS[model], SOLVERS[integrator], scalar)
        for k in range(0, n, MAX_LAUNCH_STEPS):
            wp.launch(kernel, dim=ys.shape[0], inputs=[p, h, min(MAX_LAUNCH_STEPS, n - k), ys], device=device)
    return ys.numpy().astype(np.float64)


def integrate_adaptive(
    model: str,
    y0,
    t: float,
    constants=DEFAULT_CONSTANTS,
    integrator: str = "dop853",
    rtol: float = 1e-8,
    atol: float = 1e-10,
    precision: str = "float64",
    device: str = "cpu",
    controller=None,
    h_min: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """States (N, 4) after time ``t`` from ``y0`` (N, 4) with an adaptive solver's steps.

    Returns ``(y, accepted, rejected, status)``: accepted / rejected step counts (N,)
    int32 and :class:`~dpwarp.kernels.status.Status` codes (``NO_FLIP``: reached ``t``;
    ``STEP_LIMIT``: the step fell below ``h_min``).  ``controller`` overrides the pair's
    default PI :class:`~dpwarp.kernels.embedded.StepController`.
    """
    devices.init()
    adaptive = [k for k, v in SOLVERS.items() if v.adaptive]
    if not isinstance(integrator, str) or integrator not in adaptive:
        raise _error("integrator", f"unknown adaptive integrator {integrator!r}; choose from {', '.join(adaptive)}")
    _check_names(model, precision=precision)
    if not _real(t) or not math.isfinite(t) or not t > 0:
        raise _error("t", f"must be a finite number > 0, got {t!r}")
    for name, v in (("rtol", rtol), ("atol", atol)):
        if not _real(v) or not math.isfinite(v) or not v > 0:
            raise _error(name, f"must be a finite number > 0, got {v!r}")
    if not _real(h_min) or not math.isfinite(h_min) or h_min < 0:
        raise _error("h_min", f"must be a finite number >= 0, got {h_min!r}")
    params = _params(model, constants, precision)
    scalar = SCALARS[precision]
    ys = _states(y0, scalar, device, "y0")
    steps, rejected, status = advance_adaptive(MODELS[model], params, ys, t, integrator, rtol, atol, device,
                                               controller, h_min)
    return ys.numpy().astype(np.float64), steps, rejected, status


def advance_adaptive(model, params, ys, t: float, integrator: str, rtol: float, atol: float, device: str,
                     controller=None, h_min: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Advance the states ``ys`` in place by time ``t`` (> 0, time units) with the adaptive pair
    ``integrator`` at ``rtol`` / ``atol``: the maps' own driver (the final-state observer, one
    pixel per thread, platform sin/cos, no refill) on a 1 × N tile whose states are ``ys``.

    ``model``: a device model (:data:`~dpwarp.kernels.models.MODELS`' two-link kernels, or a
    system's generated equations, :attr:`dpwarp.systems.System.generated`) and ``params`` its
    ``Params`` struct; ``ys`` a Warp array (N,) of ``vector(model.dim, scalar)``: (θ1..θn,
    ω1..ωn), rad and rad per time unit.  Each state starts its own clock at t = 0 (Hairer's
    initial step), so a run cut into several calls restarts the step control at each cut.
    Returns ``(accepted, rejected, status)``, (N,) int32 each (status as
    :func:`integrate_adaptive`'s)."""
    from .kernels.driver import make_map_kernels
    from .kernels.options import REFERENCE, device_kind
    from .kernels.sensitivity import FINAL, SensitivityParams
    from .kernels.status import MapStatus, Status

    pair = SOLVERS[integrator]
    scalar = ys.dtype._wp_scalar_type_
    n = ys.shape[0]
    k = make_map_kernels(model, pair, scalar, FINAL, device_kind(device), REFERENCE)
    ts = k.TileState()
    shape = (1, n)
    ts.z = ys.reshape(shape)
    ts.f = wp.empty(shape, dtype=ys.dtype, device=device)
    ts.ov = wp.zeros(shape, dtype=wp.types.vector(1, wp.float64), device=device)
    for name in ("status", "steps", "rejected", "rhs"):
        setattr(ts, name, wp.zeros(shape, dtype=wp.int32, device=device))
    for name in ("t", "h", "err"):
        setattr(ts, name, wp.zeros(shape, dtype=wp.float64, device=device))
    ts.active = wp.zeros(1, dtype=wp.int32, device=device)
    ts.counter = wp.zeros(1, dtype=wp.int32, device=device)
    ts.work = wp.zeros(n, dtype=wp.int64, device=device)
    sa = k.StepArgs()
    sa.params = params
    sa.ctl = pair.control(rtol, atol, h_min, float(t), controller)
    sa.t_seg = sa.t_end = float(t)
    wp.launch(k.clock_start, dim=shape, inputs=[sa.params, sa.ctl, float(t), ts], device=device)
    wp.launch(k.advance, dim=n, inputs=[sa, ts, SensitivityParams()], device=device)
    st = ts.status.numpy()[0]
    st = np.where(st == MapStatus.DONE, int(Status.NO_FLIP), st).astype(np.int32)
    return ts.steps.numpy()[0], ts.rejected.numpy()[0], st


def _check_names(model: str, integrator: str = "rk4", precision: str = "float64") -> None:
    for arg, value, table in (("model", model, MODELS), ("integrator", integrator, SOLVERS),
                              ("precision", precision, SCALARS)):
        if not isinstance(value, str) or value not in table:
            raise _error(arg, f"unknown {arg} {value!r}; choose from {', '.join(table)}")
