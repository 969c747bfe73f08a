"""``dpwarp bench``: throughput of dpwarp and of the baselines; writes OUT.json (and OUT.png), prints a table.

``--suite main`` (default): every device × precision (+ CUDA fast math) × integrator ×
model, fixed-length and flip-map runs through the engine; the same RK4 written in
NumPy, PyTorch (eager, ``torch.compile``), JAX and CUDA C (CuPy) against dpwarp's
kernel on the same grid; accuracy of each at a short horizon; a resolution sweep (cost
per pixel-step and peak memory), drawn in OUT.png.  ``--suite variants``: the kernel's
options one at a time, launch sizes, lane efficiency of patch shapes.  ``--suite
adaptive``: the cost of a reference-grade flip map, RK4 against the adaptive pairs at
equal flip-time accuracy.  ``--suite systems``: the flip map of every built-in system, the
two-link ones hand-written and generated.  ``--suite symmetry``: the main job's flip map
integrated whole and on its top half, mirrored, timed in alternation.  ``--suite kinds``:
every registered map kind on the same job, each against the flip map.  ``--suite megno``: the
shortest T at which the MEGNO map classifies regular/chaotic starts as the FTLE map does at
T = 10³, and the time ratio, beside the flip map's rate.  See docs/performance.md.
"""

from __future__ import annotations

import errno
import sys

from ..devices import DeviceError
from ..output import OutputError, OutputPlan, check_writable, encode_png, json_bytes
from ..params import ParamError
from .chart import throughput_chart
from .runner import PROG, SUITES, Bench, Settings, available_devices, chart_series, log, table
from ..cli.common import CleanParser, EXIT_FAULT, run_cli

SUITE_HELP = ("main: dpwarp against the baselines, every precision, integrator and model, a resolution sweep; "
              "variants: the kernel's options one at a time; adaptive: RK4 against the adaptive pairs at equal "
              "accuracy; systems: the flip map of every system, hand-written against generated equations; "
              "symmetry: the main job's flip map integrated whole and on its top half, mirrored; "
              "kinds: every map kind on the same job, each against the flip map; "
              "megno: the MEGNO map's time to the FTLE map's regular/chaotic classification at T = 1000; "
              "explore: the explorer's whole plane until every tile is final against flipmap of the same pixels "
              "(default %(default)s)")


def build_parser() -> CleanParser:
    p = CleanParser(prog=PROG, description=__doc__.split("\n\n")[0].split(": ", 1)[1])
    p.add_argument("--suite", choices=SUITES, default="main", help=SUITE_HELP)
    p.add_argument("--quick", action="store_true", help="small smoke run (seconds): tiny grids, rk4 float32 rod only, one baseline of each kind")
    p.add_argument("--device", default="all", help="all (cpu where Warp can compile for it, and every CUDA device), cpu, cuda:N or a comma list (default all)")
    p.add_argument("--res", type=int, default=None,
                   help="pixels per side of the main runs (default 256 on the CPU, 2048 on CUDA; adaptive 64 and 512; "
                   "symmetry 512 and 1024; kinds 64 and 1024; megno 64 and 512; quick: 32/256, adaptive 16/64, "
                   "symmetry 24/64, kinds 16/64, megno 16/64)")
    p.add_argument("--repeats", type=int, default=None, help="main and variants: timed repeats per measurement (default 5; quick 2)")
    p.add_argument("--baselines", default=None, help="main suite: comma list of baselines to run (default: all that import)")
    p.add_argument("--target", type=float, default=None, metavar="TIME",
                   help="adaptive suite: largest flip-time error allowed, in natural time units (default 1e-8)")
    p.add_argument("--methods", default=None, help="adaptive suite: comma list of solvers to compare, any of --integrator's (default rk4,dopri54,dop853)")
    p.add_argument("--budget", type=float, default=None, metavar="SECONDS",
                   help="start no new measurement after this many seconds; what was left out is listed as skipped (default: no limit)")
    p.add_argument("--out", default="bench", help="output prefix: OUT.json, and OUT.png for the main suite (default %(default)s)")
    return p


def settings_from_args(a) -> Settings:
    """The run's :class:`Settings`; raises :class:`ParamError` for a bad or misplaced option."""
    kw = {"suite": a.suite}
    if a.res is not None:
        if not 8 <= a.res <= 16384:
            raise ParamError("--res", f"must be between 8 and 16384, got {a.res}")
        kw.update(res_cpu=a.res, res_cuda=a.res, adaptive_res_cpu=a.res, adaptive_res_cuda=a.res, symmetry_res_cpu=a.res,
                  symmetry_res_cuda=a.res, kinds_res_cpu=a.res, kinds_res_cuda=a.res, megno_res_cpu=a.res,
                  megno_res_cuda=a.res)
    if a.res is not None and a.suite == "explore":
        n = a.res // 256
        if a.res % 256 or n & (n - 1):
            raise ParamError("--res", f"the explore suite's view is 256-pixel tiles, a power of two of them a side "
                             f"(256, 512, 1024, ...), got {a.res}")
        kw["explore_view"] = a.res
    if a.repeats is not None:
        if a.suite == "adaptive":
            raise ParamError("--repeats", "does not apply to --suite adaptive (it runs each setting once)")
        if not 1 <= a.repeats <= 100:
            raise ParamError("--repeats", f"must be between 1 and 100, got {a.repeats}")
        kw["repeats"] = a.repeats
        kw["explore_repeats"] = a.repeats
    if a.baselines is not None:
        from .baselines import IMPLS

        if a.suite != "main":
            raise ParamError("--baselines", f"applies to --suite main only, not {a.suite}")
        names = tuple(x.strip() for x in a.baselines.split(",") if x.strip())
        bad = [x for x in names if x not in IMPLS]
        if bad or not names:
            raise ParamError("--baselines", f"unknown {', '.join(bad) or 'empty list'}; choose from {', '.join(IMPLS)}")
        kw["baselines"] = ("dpwarp-kernel",) + names
    for opt, value in (("--target", a.target), ("--methods", a.methods)):
        if value is not None and a.suite != "adaptive":
            raise ParamError(opt, f"applies to --suite adaptive only, not {a.suite}")
    if a.target is not None:
        if not 0 < a.target < 1:  # NaN fails both
            raise ParamError("--target", f"must be between 0 and 1 time unit, got {a.target}")
        kw["adaptive_target"] = a.target
    if a.methods is not None:
        from ..kernels.solvers import SOLVERS

        methods = tuple(x.strip() for x in a.methods.split(",") if x.strip())
        choices = tuple(SOLVERS)
        bad = [x for x in methods if x not in choices]
        if bad or not methods:
            raise ParamError("--methods", f"unknown {', '.join(bad) or 'empty list'}; choose from {', '.join(choices)}")
        kw["adaptive_methods"] = methods
    if a.budget is not None:
        if not a.budget > 0:
            raise ParamError("--budget", f"must be > 0 seconds, got {a.budget}")
        kw["budget_s"] = a.budget
    return Settings.quick_settings(**kw) if a.quick else Settings(**kw)


def output_suffixes(suite: str) -> tuple[str, ...]:
    """The files a suite writes beside its prefix (only the main suite has a chart to draw)."""
    return (".json", ".png") if suite == "main" else (".json",)


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    settings = settings_from_args(a)
    # every output path is checked before any work: a folder in the way fails now, not after the run
    prefix = check_writable(a.out)
    suffixes = output_suffixes(a.suite)
    plan = OutputPlan(prefix, [prefix.name + s for s in suffixes])
    found, skipped = available_devices()
    if a.device == "all":
        devs = found
    else:
        devs = [d.strip() for d in a.device.split(",") if d.strip()]
        for d in devs:
            if d not in found:
                why = [s["reason"] for s in skipped if s["device"] == d]
                raise DeviceError(f"device {d!r} cannot run here" + (f": {why[0]}" if why else f"; available: {', '.join(found) or 'none'}"))
    if not devs:
        raise DeviceError("no device can run dpwarp kernels here")
    settings.devices = tuple(devs)
    bench = Bench(settings)
    bench.skipped.extend(s for s in skipped if s["device"] not in devs)
    try:
        bench.run(devs)
    except KeyboardInterrupt:  # the benchmark keeps nothing to resume from
        print(f"{PROG}: interrupted; no report was written", file=sys.stderr)
        return 130
    rep = bench.report(PROG.split() + (sys.argv[1:] if argv is None else list(argv)))
    files = {".json": json_bytes(rep)}
    if ".png" in suffixes:
        files[".png"] = encode_png(throughput_chart(chart_series(rep), f"dpwarp throughput vs resolution ({', '.join(rep['devices'])})"))
    try:
        with plan:
            for suffix, data in files.items():
                plan.write(prefix.name + suffix, data)
            written = plan.commit()
    except OSError as e:
        if isinstance(e, OutputError) or e.errno not in (errno.ENOSPC, errno.EDQUOT):
            raise
        # the benchmark keeps no partial results: there is nothing to resume, the run starts over
        names = ", ".join(repr(str(prefix) + s) for s in suffixes)
        print(f"{PROG}: error: {e.strerror or 'no space left'} writing {names}; nothing was written (an earlier "
              "report of that name is untouched): free some space and run the benchmark again", file=sys.stderr)
        return EXIT_FAULT
    log("wrote " + ", ".join(str(p) for p in written))
    print(table(rep))
    return 0


def entry(argv=None) -> int:
    return run_cli(PROG, main, argv)
