"""``python -m tools.lab.driver``: the advance driver's rows on each device; writes OUT.json, prints a table.

Every map kind's rate (rk4, point model, float32 and float64; beside the same runs of an
older revision with ``--old-src DIR``, a source tree such as ``git archive REV | tar -x -C
DIR``), the flip map with lane refill off and on (effective against fixed-length rate,
useful lane fraction, the CUDA C early exit on CUDA with CuPy) and, on CUDA, the
fixed-length rate by pixels in flight (the occupancy curve).  Rows: :mod:`.driver_rows`.
Run from the repository root; ``tools/gpu_driver.sh`` runs it on a GPU.
"""

from __future__ import annotations

import dataclasses
import datetime
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

from dpwarp import __version__, devices
from dpwarp.bench.runner import available_devices
from dpwarp.cli.common import CleanParser, run_cli
from dpwarp.devices import DeviceError
from dpwarp.output import check_targets, check_writable, write_json, write_outputs
from dpwarp.params import ParamError

from . import driver_rows

PROG = "tools.lab.driver"


@dataclasses.dataclass
class Settings:
    """Sizes of the rows (``res`` pixels per side of θ ∈ [−3, 3]², at rest)."""

    repeats: int = 5  # each row times max(1, repeats // 2) runs after a warm-up
    budget_s: float | None = None
    old_src: str | None = None
    map_res_cpu: int = 128
    map_res_cuda: int = 1024
    map_t_max: float = 20.0
    long_cpu: tuple = ((128, 100.0, "rod"), (64, 10000.0, "rod"))  # flip rows where refill matters: (res, t_max, model)
    long_cuda: tuple = ((1024, 100.0, "rod"), (1024, 10000.0, "rod"))
    refill_t_max_cpu: tuple = (100.0,)
    refill_t_max_cuda: tuple = (100.0, 10000.0)
    refill_res_cpu: int = 128
    refill_res_cuda: int = 1024
    occupancy_res_cuda: tuple = (1024, 512, 256, 180, 128, 90, 64)

    @classmethod
    def quick(cls, **kw) -> "Settings":
        base = dict(repeats=2, map_res_cpu=16, map_res_cuda=64, map_t_max=2.0, long_cpu=((16, 4.0, "rod"),),
                    long_cuda=((64, 4.0, "rod"),), refill_t_max_cpu=(4.0,), refill_t_max_cuda=(4.0,),
                    refill_res_cpu=16, refill_res_cuda=64, occupancy_res_cuda=(64, 32))
        base.update(kw)
        return cls(**base)


def log(msg: str) -> None:
    print(f"{PROG}: {time.strftime('%H:%M:%S')} {msg}", file=sys.stderr, flush=True)


class DriverRows:
    def __init__(self, s: Settings):
        self.s = s
        self.t_start = time.monotonic()
        self.maps: list[dict] = []
        self.refill: list[dict] = []
        self.skipped: list[dict] = []

    def out_of_time(self, what: str) -> bool:
        if self.s.budget_s is None or time.monotonic() - self.t_start < self.s.budget_s:
            return False
        if not any(s.get("what") == what for s in self.skipped):
            self.skipped.append({"what": what, "reason": "time budget"})
            log(f"time budget spent: skipping the rest of {what}")
        return True

    def run(self, device: str) -> None:
        cuda = device.startswith("cuda")
        reps = max(1, self.s.repeats // 2)
        for what, fn in (("refill", self.refill_rows), ("maps", self.map_rows)):
            try:
                fn(device, cuda, reps)
            except Exception as e:  # noqa: BLE001 - recorded, and the other rows still run
                import traceback

                traceback.print_exc(file=sys.stderr)
                self.skipped.append({"what": what, "device": device, "reason": f"failed: {type(e).__name__}: {e}"})

    def refill_rows(self, device: str, cuda: bool, reps: int) -> None:
        stop = lambda: self.out_of_time("refill")  # noqa: E731
        res = self.s.refill_res_cuda if cuda else self.s.refill_res_cpu
        tmaxes = self.s.refill_t_max_cuda if cuda else self.s.refill_t_max_cpu
        self.refill += driver_rows.refill_rows(device, res, tmaxes, reps, log, stop=stop)
        if cuda:  # what the last launches' few pixels can reach
            self.refill += driver_rows.occupancy_rows(device, self.s.occupancy_res_cuda, reps, log, stop=stop)

    def map_rows(self, device: str, cuda: bool, reps: int) -> None:
        stop = lambda: self.out_of_time("maps")  # noqa: E731
        for lres, ltmax, lmodel in (self.s.long_cuda if cuda else self.s.long_cpu):
            self.maps += driver_rows.map_rates(device, lres, ltmax, 1 if ltmax > 1000 else reps, self.s.old_src, log,
                                               precisions=("float32",), kinds=(("flip", {}),), stop=stop, model=lmodel)
        res = self.s.map_res_cuda if cuda else self.s.map_res_cpu
        self.maps += driver_rows.map_rates(device, res, self.s.map_t_max, reps, self.s.old_src, log, stop=stop)

    def report(self, devs: list[str], command: list[str]) -> dict:
        return {
            "schema": "dpwarp-lab-driver/1",
            "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "command": command,
            "machine": {"host": platform.node(), "platform": platform.platform(), "cpu_count": os.cpu_count()},
            "devices": [devices.describe(d) for d in devs],
            "versions": {"dpwarp": __version__, "warp": wp.config.version, "numpy": np.__version__},
            "settings": dataclasses.asdict(self.s),
            "units": {"steps_per_s": "pendulum-steps per second", "times": "seconds"},
            "driver_maps": self.maps,
            "driver_refill": self.refill,
            "skipped": self.skipped,
        }


def build_parser() -> CleanParser:
    p = CleanParser(prog=PROG, description=__doc__.split("\n\n")[0].split(": ", 1)[1])
    p.add_argument("--device", default="all", help="all, cpu, cuda:N or a comma list (default all)")
    p.add_argument("--quick", action="store_true", help="tiny grids and short runs (seconds on the CPU)")
    p.add_argument("--repeats", type=int, default=None, help="timed runs per row: max(1, repeats // 2) (default 5; quick 2)")
    p.add_argument("--budget", type=float, default=None, metavar="SECONDS", help="start no new row after this many seconds")
    p.add_argument("--old-src", default=None, metavar="DIR", help="a source tree of an older revision, measured beside each map")
    p.add_argument("--out", default="driver", help="output prefix: OUT.json (default %(default)s)")
    return p


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    kw = {}
    if a.repeats is not None:
        if not 1 <= a.repeats <= 100:
            raise ParamError("--repeats", f"must be between 1 and 100, got {a.repeats}")
        kw["repeats"] = a.repeats
    if a.budget is not None:
        if not a.budget > 0:
            raise ParamError("--budget", f"must be > 0 seconds, got {a.budget}")
        kw["budget_s"] = a.budget
    if a.old_src is not None:
        if not Path(a.old_src, "dpwarp", "maps.py").is_file():
            raise ParamError("--old-src", f"{a.old_src!r} holds no dpwarp source tree")
        kw["old_src"] = str(Path(a.old_src).resolve())
    prefix = check_writable(a.out)
    check_targets([prefix.with_name(prefix.name + ".json")])
    found, skipped = available_devices()
    devs = found if a.device == "all" else [d.strip() for d in a.device.split(",") if d.strip()]
    bad = [d for d in devs if d not in found]
    if bad or not devs:
        raise DeviceError(f"cannot run on {', '.join(bad) or 'any device'} here; available: {', '.join(found) or 'none'}")
    rows = DriverRows(Settings.quick(**kw) if a.quick else Settings(**kw))
    rows.skipped.extend(s for s in skipped if s["device"] not in devs)
    for d in devs:
        log(f"device {devices.describe(d)}")
        rows.run(d)
    rep = rows.report(devs, PROG.split() + (sys.argv[1:] if argv is None else list(argv)))
    written = write_outputs(prefix, {".json": lambda p: write_json(p, rep)})
    log("wrote " + ", ".join(str(p) for p in written))
    print("\n".join(driver_rows.table_lines(rep)
                    + [f"skipped {s.get('what', s.get('device', '?'))}: {s['reason'][:110]}" for s in rep["skipped"]]))
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(PROG, main))
