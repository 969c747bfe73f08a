"""``explore``: serve the interactive explorer of the chaos maps on a local web page."""

from __future__ import annotations

import asyncio
import sys

from ..params import ParamError
from .common import CleanParser, run_cli

PROG = "dpwarp explore"


def build_parser() -> CleanParser:
    p = CleanParser(
        prog=PROG,
        description="Serve a local web page that pans and zooms the (θ1, θ2) plane of the double pendulum's maps "
        "(flip time, FTLE, horizon, energy drift, trust). Every view is computed for that view, tile by tile, coarse "
        "first; click a start to animate it beside its twin. See docs/explore.md.",
    )
    g = p.add_argument_group("serving")
    g.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default %(default)s: this machine only; 0.0.0.0 exposes the "
                   "server, and its compute, to the network)")
    g.add_argument("--port", type=int, default=8765, help="port (default %(default)s; 0: any free port)")
    g.add_argument("--device", default="auto",
                   help="auto (CUDA if present, else cpu), cpu, cuda, cuda:N, all, or a comma list (default auto)")
    g.add_argument("--workers", type=int, default=None,
                   help="tiles computed at once per device (default: one per core on the CPU, 1 per GPU)")
    g.add_argument("--cache", default=None, metavar="DIR",
                   help="also keep every computed tile on disk in DIR (a tile store per tile), so a restarted "
                   "server does not compute it again (default: memory only)")
    g.add_argument("--cache-mb", type=int, default=512, help="memory for finished tiles, MiB (default %(default)s)")
    g.add_argument("--quiet", action="store_true", help="print only the URL")
    c = p.add_argument_group("caps: what one request may cost")
    c.add_argument("--tile-px", type=int, default=256,
                   help="tile edge on screen and its full resolution, a power of two (default %(default)s; the "
                   "first pass of a tile is computed at a quarter of it)")
    c.add_argument("--max-res", type=int, default=512, help="largest tile resolution a request may ask for "
                   "(default %(default)s)")
    c.add_argument("--max-t-max", type=float, default=10000.0, help="longest t_max a view may ask for, "
                   "sqrt(l1/g) (default %(default)g)")
    c.add_argument("--max-tile-steps", type=float, default=5e10,
                   help="pendulum-steps of one tile at most, max-res^2 x steps (default %(default)g)")
    c.add_argument("--slice-seconds", type=float, default=5.0,
                   help="integration time of one tile request at most: a tile advances in time slices, its state "
                   "kept between them, and the page asks for the next (default %(default)g)")
    c.add_argument("--state-mb", type=int, default=256,
                   help="memory for the states of unfinished tiles, MiB; beyond it they are spilled to the cache "
                   "folder (or a temporary one) as .npz files (default %(default)s)")
    c.add_argument("--max-queue", type=int, default=256, help="tiles queued or running at once at most; more "
                   "requests are answered 503 (default %(default)s)")
    c.add_argument("--traj-t-max", type=float, default=200.0,
                   help="longest time a clicked pendulum is animated, sqrt(l1/g) (default %(default)g)")
    return p


def _main(argv: list[str] | None) -> int:
    a = build_parser().parse_args(argv)
    try:
        import aiohttp  # noqa: F401  (the explore extra)
    except ImportError:
        raise ParamError("explore", "needs aiohttp: pip install 'dpwarp[explore]'") from None
    from ..explore.server import Explorer
    from ..explore.view import Limits

    if not 0 <= a.port <= 65535:
        raise ParamError("--port", f"must be between 0 and 65535, got {a.port}")
    if a.workers is not None and not 1 <= a.workers <= 256:
        raise ParamError("--workers", f"must be between 1 and 256, got {a.workers}")
    if not 1 <= a.cache_mb <= 1 << 20:
        raise ParamError("--cache-mb", f"must be between 1 and 1048576, got {a.cache_mb}")
    if not 1 <= a.state_mb <= 1 << 20:
        raise ParamError("--state-mb", f"must be between 1 and 1048576, got {a.state_mb}")
    limits = Limits(tile_px=a.tile_px, max_res=a.max_res, max_t_max=a.max_t_max, max_tile_steps=a.max_tile_steps,
                    slice_seconds=a.slice_seconds, max_queue=a.max_queue, traj_t_max=a.traj_t_max)
    explorer = Explorer(limits, device=a.device, cache_dir=a.cache, cache_bytes=a.cache_mb << 20,
                        state_bytes=a.state_mb << 20, workers=a.workers)
    if a.host not in ("127.0.0.1", "localhost", "::1") and not a.quiet:
        print(f"{PROG}: warning: listening on {a.host}: anyone who can reach it can make this machine compute",
              file=sys.stderr)
    try:
        return asyncio.run(_serve(explorer, a))
    except KeyboardInterrupt:  # the normal way to stop a server
        print(f"{PROG}: stopped", file=sys.stderr)
        return 0


async def _serve(explorer, a) -> int:
    from ..explore import compute

    try:
        runner, url = await explorer.start(a.host, a.port)
    except OSError as e:
        explorer.scheduler.close()
        print(f"{PROG}: error: --port: cannot listen on {a.host}:{a.port}: {e.strerror or e}", file=sys.stderr)
        return 2
    where = ", ".join(compute.describe_device(d) for d in explorer.devices)
    print(f"{PROG}: open {url}", flush=True)
    if not a.quiet:
        print(f"{PROG}: computing on {where}; Ctrl-C stops the server", file=sys.stderr, flush=True)
    try:
        await asyncio.Event().wait()
    finally:
        await runner.cleanup()
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run the explorer's server until Ctrl-C; bad options give one line and exit code 2."""
    return run_cli(PROG, _main, argv)


if __name__ == "__main__":
    sys.exit(main())
