"""Shared command-line plumbing: argument groups, parameter building and clean errors."""

from __future__ import annotations

import argparse
import errno
import os
import sys
from typing import Callable

from ..devices import DeviceError
from ..kernels.solvers import SOLVERS
from ..kinds.base import finite_float
from ..output import OutputError
from ..params import PRECISIONS, TIME_UNITS, ParamError, RunParams, parse_res
from ..systems import ALIASES, SYSTEMS

EXIT_USAGE = 2


class CleanParser(argparse.ArgumentParser):
    """argparse that reports a bad argument in one line and exits 2 (no usage dump)."""

    def error(self, message):  # noqa: D401 - argparse API
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see --help)\n")


def given_options(build_parser, argv: list[str] | None) -> set[str]:
    """The destinations of the options written on the command line ``argv`` of the parser
    ``build_parser()`` makes (defaults left out)."""
    q = build_parser()
    q._defaults.clear()
    for action in q._actions:
        action.default = argparse.SUPPRESS
    return set(vars(q.parse_args(argv)))


def device_spec(text: str) -> str:
    """``--device``: an empty value means ``auto``, as in ``dpwarp explore`` and the Python API."""
    return text if text else "auto"


def pair(text: str) -> tuple[float, float]:
    parts = text.split(",")
    if len(parts) == 1:
        v = finite_float(parts[0])
        return (v, v)
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"expected A or A,B, got {text!r}")
    return (finite_float(parts[0]), finite_float(parts[1]))


def scale_range(text: str) -> tuple[float, float]:
    """``--scale LO,HI``: two finite numbers (checked against the map kind by
    :func:`dpwarp.kinds.fixed_scale`)."""
    parts = text.split(",")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"expected LO,HI (two numbers), got {text!r}")
    return (finite_float(parts[0]), finite_float(parts[1]))


def add_color_range(g, help: str) -> None:
    """``--scale LO,HI``: a colour scale fixed by hand (the map's units)."""
    g.add_argument("--scale", type=scale_range, default=None, metavar="LO,HI", help=help)


def links(text: str) -> tuple[float, ...]:
    """``--m``/``--l``: one number per link, comma-separated."""
    try:
        return tuple(finite_float(x) for x in text.split(","))
    except argparse.ArgumentTypeError as e:
        raise argparse.ArgumentTypeError(f"expected numbers separated by commas, got {text!r} ({e})") from None


def angle_list(text: str) -> tuple[float, ...]:
    """``--fixed``: radians, comma-separated (empty: none)."""
    return links(text) if text.strip() else ()


def named_value(text: str) -> tuple[str, float]:
    """``--param NAME=VALUE``."""
    name, eq, value = text.partition("=")
    if not eq or not name.strip():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    return (name.strip(), finite_float(value))


def plane_pair(text: str) -> tuple[int, int]:
    """``--plane I,J``: the two angles (1-based, as θ1, θ2, θ3) a map sweeps."""
    parts = text.split(",")
    try:
        i, j = (int(x) for x in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected two angle numbers I,J such as 1,3, got {text!r}") from None
    return (i, j)


def system_name(text: str) -> str:
    """``--system``: a built-in's name or a ``.py`` file."""
    if text.endswith(".py") or text in SYSTEMS or text in ALIASES:
        return text
    raise argparse.ArgumentTypeError(f"unknown system {text!r} (choose from {', '.join([*SYSTEMS, *ALIASES])}, "
                                     "or FILE.py)")


def add_physics(p: argparse.ArgumentParser, default_model: str = "rod") -> None:
    g = p.add_argument_group("physics (masses in any unit, lengths in metres, g in m/s²)")
    g.add_argument("--system", "--model", dest="model", type=system_name, default=default_model, metavar="NAME",
                   help="; ".join(f"{k}: {v.description}" for k, v in SYSTEMS.items())
                   + "; or FILE.py, a file that defines q, w, params, T and V with SymPy (docs/systems.md)"
                   + " (chain-2 and chain-3 are point and triple; default %(default)s)")
    g.add_argument("--m1", type=finite_float, default=1.0, help="mass of arm 1 (default 1)")
    g.add_argument("--m2", type=finite_float, default=1.0, help="mass of arm 2 (default 1)")
    g.add_argument("--l1", type=finite_float, default=1.0, help="length of arm 1 (default 1)")
    g.add_argument("--l2", type=finite_float, default=1.0, help="length of arm 2 (default 1)")
    g.add_argument("--m", type=links, default=(), metavar="M1,M2,...",
                   help="the mass of every link, e.g. --m 1,0.8,0.6 for a triple pendulum (default: m1, m2, then 1)")
    g.add_argument("--l", type=links, default=(), metavar="L1,L2,...",
                   help="the length of every link (default: l1, l2, then 1)")
    g.add_argument("--g", type=finite_float, default=9.81, help="gravity (default 9.81); with --time-unit natural only l2/l1 and m2/m1 matter")
    g.add_argument("--omega1", type=finite_float, default=0.0, help="initial angular velocity of arm 1, rad per time unit (default 0)")
    g.add_argument("--omega2", type=finite_float, default=0.0, help="initial angular velocity of arm 2, rad per time unit (default 0)")
    g.add_argument("--plane", type=plane_pair, default=(1, 2), metavar="I,J",
                   help="systems of three or more links: the two angles the map's axes sweep, e.g. 1,3 for "
                   "(θ1, θ3); --center, --span and --omega1/--omega2 then apply to them (default 1,2)")
    g.add_argument("--fixed", type=angle_list, default=(), metavar="A,...",
                   help="systems of three or more links: the start angles of the angles not swept, in order, rad "
                   "(default 0)")
    g.add_argument("--param", type=named_value, action="append", default=[], metavar="NAME=VALUE",
                   help="a system from a file (--system FILE.py): one of its parameters, e.g. --param k=0.3 "
                   "(repeat for more; the others keep the file's defaults)")
    g.add_argument("--generated", action="store_true",
                   help="point, rod: integrate the equations generated from the Lagrangian instead of the "
                   "hand-written kernels (they agree to rounding; see docs/systems.md)")


def add_window(p: argparse.ArgumentParser, default_res: int = 1024, res_help: str | None = None) -> None:
    """``--res``, ``--center``, ``--span`` (``res_help``: the help of ``--res`` where a command takes
    only N, e.g. the volume's cube)."""
    g = p.add_argument_group("window (radians; θ1 left→right, θ2 bottom→top; must stay inside (−π, π))")
    # kept as written: params_from_args reads it (parse_res), so a bad size is a ParamError naming --res
    g.add_argument("--res", default=str(default_res), metavar="N" if res_help else "N or W,H",
                   help=(res_help or "image size in pixels: N × N, or W,H: W wide (θ1, columns) by H high (θ2, "
                         "rows)") + " (default %(default)s)")
    g.add_argument("--center", type=pair, default=(0.0, 0.0), metavar="C or C1,C2", help="window centre (θ1, θ2) in rad (default 0,0)")
    g.add_argument("--span", type=pair, default=(3.0, 3.0), metavar="S or S1,S2",
                   help="half-width of the window in rad: θ ∈ [C − S, C + S] (default 3, Wikipedia's [−3, 3])")


def add_integration(p: argparse.ArgumentParser, default_t_max: float = 100.0) -> None:
    g = p.add_argument_group("integration (times in the time unit: natural = √(l1/g), seconds = s)")
    g.add_argument("--t-max", type=finite_float, default=default_t_max, help="longest time integrated (default %(default)s)")
    g.add_argument("--dt", type=finite_float, default=0.01, help="largest step; the run uses t_max/ceil(t_max/dt) (default %(default)s)")
    g.add_argument("--time-unit", choices=TIME_UNITS, default="natural", help="default %(default)s")
    g.add_argument("--integrator", choices=sorted(SOLVERS), default="rk4",
                   help="; ".join(f"{k}: {v.description}" for k, v in SOLVERS.items()) + " (default %(default)s)")
    # adaptive solvers: per-pendulum error control (docs/adaptive.md)
    adaptive = "/".join(k for k, v in SOLVERS.items() if v.adaptive)
    g.add_argument("--rtol", type=finite_float, default=None,
                   help=f"{adaptive}: relative error tolerance per step (default 1e-8, float32 1e-5)")
    g.add_argument("--atol", type=finite_float, default=None,
                   help=f"{adaptive}: absolute error tolerance per step, rad and rad per time unit "
                   "(default rtol/100); with these --dt sets only the progress granularity")
    g.add_argument("--precision", choices=PRECISIONS, default="float64", help="default %(default)s")
    g.add_argument("--fast-math", action="store_true",
                   help="fast math: CUDA --use_fast_math; on the CPU, FMA contraction and 512-bit vectors in float64 (faster, last bits differ; see docs/performance.md)")
    g.add_argument("--device", default="auto", type=device_spec,
                   help="auto (CUDA if present, else cpu; also an empty value), cpu, cuda, cuda:N, all (every CUDA "
                   "device), or a comma list such as cuda:0,cuda:1: tiles are dealt to every listed device (default auto)")
    g.add_argument("--tile", type=int, default=None,
                   help="tile edge in pixels (default 2048 on CUDA, 128 on CPU; a resumed run keeps its own)")


def add_scale(p: argparse.ArgumentParser) -> None:
    """Options of tiled runs: resume, Dask clusters, pyramids (see docs/scale.md)."""
    g = p.add_argument_group("scale (tiles are kept in OUT.tiles/: rerun the same command to resume after a kill)")
    g.add_argument("--force", action="store_true",
                   help="discard OUT.tiles/ and start afresh (needed when it holds a run with other parameters); "
                   "where its manifest is damaged, rebuild it, keeping the tiles whose headers show they belong "
                   "to this run")
    g.add_argument("--discard-tiles", action="store_true", help="delete OUT.tiles/ once the outputs are written")
    g.add_argument("--no-symmetry", action="store_true",
                   help="integrate every pixel; by default a map that is point-symmetric at rest on a window centred "
                   "on (0, 0) is integrated on its top half only and mirrored, the same map bit for bit")
    g.add_argument("--pyramid", choices=("auto", "on", "off"), default="auto",
                   help="also write a Deep Zoom pyramid OUT.dzi + OUT_files/ + viewer OUT.html; auto: above 16384² "
                   "(always above 32768², where no PNG is written). Default %(default)s")
    g.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the tiles as tasks on a running Dask cluster (tcp://host:8786 or a scheduler JSON "
                   "file); --device then applies on each worker. Needs pip install 'dpwarp[dask]'")
    g.add_argument("--workers", type=int, default=None, metavar="N",
                   help="run the tiles on a local Dask cluster of N worker processes")


def check_scale(a: argparse.Namespace) -> None:
    if a.workers is not None and a.scheduler:
        raise ParamError("--workers", "give either --workers (a local Dask cluster) or --scheduler, not both")
    if a.workers is not None and not 1 <= a.workers <= 4096:
        raise ParamError("--workers", f"must be between 1 and 4096, got {a.workers}")


def params_from_args(a: argparse.Namespace, **extra) -> RunParams:
    return RunParams(
        model=a.model, m1=a.m1, m2=a.m2, l1=a.l1, l2=a.l2, g=a.g, omega1=a.omega1, omega2=a.omega2,
        center1=a.center[0], center2=a.center[1], span1=a.span[0], span2=a.span[1],
        res=parse_res(a.res), t_max=a.t_max, dt=a.dt, integrator=a.integrator, precision=a.precision,
        time_unit=a.time_unit, fast_math=a.fast_math, rtol=a.rtol, atol=a.atol,
        masses=getattr(a, "m", ()), lengths=getattr(a, "l", ()),
        plane=getattr(a, "plane", (1, 2)), fixed=getattr(a, "fixed", ()),
        generated=getattr(a, "generated", False), values=tuple(getattr(a, "param", [])), **extra,
    )


FIGURE_SUFFIX = ".figure.png"
FIGURE_SIZE = 512


def add_figure(g) -> None:
    g.add_argument("--figure", action="store_true",
                   help=f"also write OUT{FIGURE_SUFFIX}: the map about {FIGURE_SIZE} px wide with theta1/theta2 axes in "
                   "radians, a colourbar with units (or the legend of the bands / trust codes), a title and the settings")


def figure_writer(run, params: RunParams, render, kind: str, lo: float, hi: float, log: bool, colormap: str,
                  units: str, missing, mode: str = "log", options=None):
    """A function returning the PNG bytes of the labelled figure of ``run``'s finished map,
    drawn from a bounded preview of its tiles with the same ``render`` as NAME.png
    (``options``: the map's options, for a categorical kind's legend)."""

    def write() -> bytes:
        import numpy as np

        from .. import figure
        from ..output import encode_png

        display = figure.display_size(params.res, FIGURE_SIZE)
        shown_w, shown_h = figure.display_dims(display)
        values, status = run.preview(2 * max(shown_w, shown_h))
        side = figure.map_side(kind, lo, hi, log, colormap, units, shown_h, missing, render=mode, options=options,
                               t_max=params.t_max, show_missing=bool(np.isnan(values).any()), params=params)
        fig = figure.map_figure(render(values, status), figure.map_title(kind, params.model),
                                figure.figure_subtitle(params, kind, options), params.theta1_edges(),
                                params.theta2_edges(), side, display, figure.axis_labels(params))
        return encode_png(fig)

    return write


def check_map_outputs(a: argparse.Namespace, prefix, params: RunParams, status_npy: bool = False,
                      extra: tuple = ()) -> None:
    """Before any work, the figure's font (with ``--figure``: :class:`~dpwarp.typeset.FontError`
    if it is missing or damaged) and the map command's :func:`~dpwarp.pyramid.output_plan`: every file it
    will write (``prefix``.npy/.png/.json, .status.npy, the figure, the pyramid) must be
    replaceable and its tile folder a folder if it exists (else
    :class:`~dpwarp.output.OutputError`), and the temporaries of those outputs that a killed
    run left are deleted (only those whose process is gone).  ``extra``: the suffixes of more
    files the map kind writes (its ``extra_files``)."""
    from ..pyramid import output_plan, want_png, want_pyramid
    from ..tilestore import tiles_folder
    from ..typeset import check_font

    if a.figure:
        check_font()  # a missing or damaged figure font is one line before any work, not after the map
    output_plan(prefix, checked=(tiles_folder(prefix).name,), stale=(prefix.name + FIGURE_SUFFIX,),
                png=want_png(params.res), status_npy=status_npy, pyramid=want_pyramid(params.res, a.pyramid),
                extra=[".json"] + ([FIGURE_SUFFIX] if a.figure else []) + list(extra))


def check_tile(a: argparse.Namespace) -> None:
    if a.tile is not None and not 1 <= a.tile <= 16384:
        raise ParamError("--tile", f"must be between 1 and 16384, got {a.tile}")


EXIT_FAULT = 1


def describe_os_error(e: OSError, resumes: bool = False) -> str:
    """One line for a failed file operation: what went wrong, on which path, what to do
    (``resumes``: the command keeps its finished tiles, so a rerun goes on from them)."""
    what = e.strerror or str(e) or type(e).__name__
    where = " ".join(repr(os.fspath(f)) for f in (e.filename, e.filename2) if f is not None)
    space = "; free some space and rerun the command" + (" (finished tiles are kept)" if resumes else "")
    hint = {errno.ENOSPC: space,
            errno.EDQUOT: space,
            errno.EACCES: "; check the permissions or pick another --out",
            errno.EPERM: "; check the permissions or pick another --out",
            errno.EROFS: "; pick another --out",
            errno.ENAMETOOLONG: "; pick a shorter --out",
            errno.EISDIR: "; a folder is in the way: move it or pick another --out"}.get(e.errno, "")
    return f"{what}{': ' + where if where else ''}{hint}"


def run_cli(prog: str, main: Callable[[list[str] | None], int], argv: list[str] | None = None,
            resumes: bool = False) -> int:
    """Run ``main`` and turn every expected failure into one error line and a non-zero exit:
    2 for bad input (an option to change), 1 for a fault (disk full, a damaged file, too
    little memory), 130 for Ctrl-C.  No traceback: a bug still shows one.  ``resumes``: the
    command keeps finished tiles (NAME.tiles/), so the messages say a rerun goes on from them."""
    from ..tilestore import CorruptTile

    kept = " (finished tiles are kept)" if resumes else ""
    try:
        return main(argv)
    except ParamError as e:
        print(f"{prog}: error: {e.option}: {e.message}", file=sys.stderr)
    except (DeviceError, OutputError) as e:
        opt = "--device" if isinstance(e, DeviceError) else "--out"
        print(f"{prog}: error: {opt}: {e}", file=sys.stderr)
    except CorruptTile as e:
        print(f"{prog}: error: {e}; rerun the command", file=sys.stderr)
        return EXIT_FAULT
    except MemoryError:
        print(f"{prog}: error: out of memory; try a smaller --res or --tile{kept}", file=sys.stderr)
        return EXIT_FAULT
    except OSError as e:
        print(f"{prog}: error: {describe_os_error(e, resumes)}", file=sys.stderr)
        return EXIT_FAULT
    except KeyboardInterrupt:
        again = "; rerun the same command to resume from its finished tiles" if resumes else ""
        print(f"{prog}: interrupted; no output was written{again}", file=sys.stderr)
        return 130
    return EXIT_USAGE


def run_metadata_fields(prog: str, argv: list[str] | None, params: RunParams) -> dict:
    """The JSON fields of every run's provenance: program, versions, time, command, parameters,
    steps and the system (its name, links, equations, plane and start state)."""
    import datetime

    import warp as wp

    from .. import __version__

    return {
        "program": prog,
        "dpwarp_version": __version__,
        "warp_version": wp.config.version,
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "command": prog.split() + (sys.argv[1:] if argv is None else list(argv)),
        "params": params.to_dict(),
        "n_steps": params.n_steps,
        "step": params.h,
        "time_unit": params.time_unit_label,
        "system": {"name": params.model, "n": params.system.n, "description": params.system.description,
                   "equations": "generated" if params.generated or not params.two_link else "hand-written",
                   "plane": list(params.plane), "start_state": params.start_state().tolist()},
    }


def run_metadata(prog: str, argv: list[str] | None, params: RunParams, run, result, stats, counts: dict) -> dict:
    """The JSON fields every map command writes: provenance, parameters, grid, device and cost.

    ``run`` is the :class:`~dpwarp.tiled_run.TiledRun`, ``result`` its MapResult and ``stats``
    its store's statistics; callers add their map-specific fields.
    """
    import platform

    from .. import devices

    adaptive = {}
    if params.solver.adaptive:  # accepted steps are the pendulum-steps
        adaptive = {"adaptive": {"rtol": params.rtol, "atol": params.atol, "accepted_steps": stats.steps,
                                 "rejected_steps": stats.rejected, "rhs_evaluations": stats.rhs_evaluations}}
    return {
        **adaptive,
        **run_metadata_fields(prog, argv, params),
        "grid": f"column j: {params.axis_names[0]} increasing left to right; row i: {params.axis_names[1]} "
                "decreasing top to bottom; pixel centres",
        "theta1_range": list(params.theta1_edges()),
        "theta2_range": list(params.theta2_edges()),
        "device": ", ".join(devices.describe(d) for d in run.devices) if run.client is None else run.where(),
        "dtype": params.precision,
        "tile_size": result.tile_size,
        "elapsed_s": run.elapsed_s,
        "pendulum_steps": stats.steps,
        "pendulum_steps_per_s": run.steps_computed / run.elapsed_s if run.elapsed_s > 0 else None,
        "tiles": run.tiles_meta(),
        "symmetry": run.symmetry_meta(),
        "status_counts": counts,
        "host": platform.node(),
        "python": platform.python_version(),
    }
