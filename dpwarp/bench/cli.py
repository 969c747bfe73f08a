"""``bench``: throughput of dpwarp and of the baselines; writes OUT.json, OUT.png, prints a table.

``--suite main`` (default): every device × precision (+ CUDA fast math) × integrator ×
model, fixed-length and flip-map runs through the engine; the same RK4 written in
NumPy, PyTorch (eager, ``torch.compile``), JAX and CUDA C (CuPy) against dpwarp's
kernel on the same grid; accuracy of each at a short horizon; the arithmetic floor;
a resolution sweep (cost per pixel-step and peak memory).  ``--suite variants``:
the kernel's options one at a time, launch sizes, lane efficiency of patch shapes.
``--suite driver``: every map kind's rate (beside ``--old-src``), lane refill on/off.
"""

from __future__ import annotations

import sys
from pathlib import Path

from ..devices import DeviceError
from ..output import check_writable, encode_png, write_bytes, write_json, write_outputs
from ..params import ParamError
from .chart import throughput_chart
from .runner import SUITES, Bench, Settings, available_devices, chart_series, log, table
from ..cli.common import CleanParser, run_cli

PROG = "bench"


def build_parser() -> CleanParser:
    p = CleanParser(prog=PROG, description=__doc__.split("\n\n")[0].split(": ", 1)[1])
    p.add_argument("--suite", choices=SUITES, default="main", help="main: the full benchmark; variants: what limits the kernel (default %(default)s)")
    p.add_argument("--quick", action="store_true", help="small smoke run (seconds): tiny grids, rk4 float32 rod only, one baseline of each kind")
    p.add_argument("--device", default="all", help="all (cpu where Warp can compile for it, and every CUDA device), cpu, cuda:N or a comma list (default all)")
    p.add_argument("--res", type=int, default=None, help="pixels per side of the main runs (default 256 on the CPU, 2048 on CUDA; quick: 32/256)")
    p.add_argument("--repeats", type=int, default=None, help="timed repeats per measurement (default 5; quick 2)")
    p.add_argument("--baselines", default=None, help="comma list of baselines to run (default: all that import)")
    p.add_argument("--budget", type=float, default=None, metavar="SECONDS",
                   help="start no new measurement after this many seconds; what was left out is listed as skipped (default: no limit)")
    p.add_argument("--old-src", default=None, metavar="DIR",
                   help="driver suite: a source tree of an older revision (git archive REV | tar -x -C DIR) measured beside each map")
    p.add_argument("--out", default="bench", help="output prefix: OUT.json and OUT.png (default %(default)s)")
    return p


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    kw = {"suite": a.suite}
    if a.res is not None:
        if not 8 <= a.res <= 16384:
            raise ParamError("--res", f"must be between 8 and 16384, got {a.res}")
        kw.update(res_cpu=a.res, res_cuda=a.res)
    if a.repeats is not None:
        if not 1 <= a.repeats <= 100:
            raise ParamError("--repeats", f"must be between 1 and 100, got {a.repeats}")
        kw["repeats"] = a.repeats
    if a.baselines is not None:
        from .baselines import IMPLS

        names = tuple(x.strip() for x in a.baselines.split(",") if x.strip())
        bad = [x for x in names if x not in IMPLS]
        if bad:
            raise ParamError("--baselines", f"unknown {', '.join(bad)}; choose from {', '.join(IMPLS)}")
        kw["baselines"] = ("dpwarp-kernel",) + names
    if a.budget is not None:
        if not a.budget > 0:
            raise ParamError("--budget", f"must be > 0 seconds, got {a.budget}")
        kw["budget_s"] = a.budget
    if a.old_src is not None:
        if not Path(a.old_src, "dpwarp", "maps.py").is_file():
            raise ParamError("--old-src", f"{a.old_src!r} holds no dpwarp source tree")
        kw["old_src"] = str(Path(a.old_src).resolve())
    prefix = check_writable(a.out)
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
    settings = Settings.quick_settings(**kw) if a.quick else Settings(**kw)
    settings.devices = tuple(devs)
    bench = Bench(settings)
    bench.skipped.extend(s for s in skipped if s["device"] not in devs)
    bench.run(devs)
    rep = bench.report([PROG] + (sys.argv[1:] if argv is None else list(argv)))
    series = chart_series(rep)
    title = f"dpwarp throughput vs resolution ({', '.join(rep['devices'])})"
    png = encode_png(throughput_chart(series, title))
    written = write_outputs(Path(prefix), {".json": lambda p: write_json(p, rep), ".png": lambda p: write_bytes(p, png)})
    log("wrote " + ", ".join(str(p) for p in written))
    print(table(rep))
    return 0


def entry(argv=None) -> int:
    return run_cli(PROG, main, argv)
