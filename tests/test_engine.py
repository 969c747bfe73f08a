"""run_map: dynamic dealing of tiles to several workers, the tile store, callbacks."""

import threading

import numpy as np
import pytest

from dpwarp.engine import run_map
from dpwarp.flipmap import FlipTile
from dpwarp.params import RunParams
from dpwarp.tilestore import TileStore

P = RunParams(res=48, t_max=4.0, dt=0.05)


@pytest.fixture(scope="module")
def reference():
    """One worker thread, no store: the map every other way of running must reproduce bitwise."""
    return run_map(P, FlipTile, "cpu", tile_size=12, workers=1)


def same(a, b):
    np.testing.assert_array_equal(a.values, b.values)
    np.testing.assert_array_equal(a.status, b.status)
    assert a.pendulum_steps == b.pendulum_steps


class Rendezvous:
    """A real FlipTile whose first ``n`` jobs wait in ``start()`` until ``n`` are started at
    once: the run can only finish if ``n`` workers each took a tile concurrently."""

    def __init__(self, n):
        self.barrier = threading.Barrier(n, timeout=60)
        self.count = 0
        self.lock = threading.Lock()

    def __call__(self, params, tile, device):
        job = FlipTile(params, tile, device)
        if tile.rows == 1 and tile.cols == 1:  # run_map's warm-up job
            return job
        with self.lock:
            self.count += 1
            wait = self.count <= self.barrier.parties
        if wait:
            start = job.start

            def start_then_wait():
                start()
                self.barrier.wait()

            job.start = start_then_wait
        return job


def test_several_workers_deal_tiles_dynamically(reference):
    n = 4
    seen = []
    lock = threading.Lock()

    def on_tile(tile, result, device):
        with lock:
            seen.append((tile.index, threading.current_thread().name, device))

    r = run_map(P, Rendezvous(n), "cpu", tile_size=12, workers=n, on_tile=on_tile)
    same(r, reference)
    assert sorted(i for i, _, _ in seen) == list(range(16))  # every tile exactly once
    assert len({name for _, name, _ in seen}) == n  # all four workers got tiles
    assert {d for _, _, d in seen} == {"cpu"} and r.tiles_computed == 16 and r.tiles_reused == 0


def test_device_list_is_accepted(reference):
    r = run_map(P, FlipTile, ["cpu"], tile_size=12, workers=3)
    same(r, reference)
    assert r.devices == ["cpu"]


def test_tile_size_does_not_change_the_map(reference):
    r = run_map(P, FlipTile, "cpu", tile_size=7, workers=2)
    # the maps only: a kernel may count steps per SIMD lane group, which depends on tile width
    np.testing.assert_array_equal(r.values, reference.values)
    np.testing.assert_array_equal(r.status, reference.status)


def test_store_skips_finished_tiles(tmp_path, reference):
    key = {"map": "flip", "params": P.to_dict()}
    computed = []
    with TileStore.open(tmp_path / "m.tiles", key, P.res, tile_size=12) as st:
        r = run_map(P, FlipTile, "cpu", store=st, keep_map=False, workers=2)
        assert r.values is None and r.status is None and r.tiles_computed == 16
        assert st.complete and st.stats().steps == reference.pendulum_steps
        st.discard(5)
        st.discard(11)
        r = run_map(P, FlipTile, "cpu", store=st, on_tile=lambda t, res, d: computed.append(t.index))
    assert sorted(computed) == [5, 11] and r.tiles_computed == 2 and r.tiles_reused == 14
    np.testing.assert_array_equal(r.values, reference.values)
    np.testing.assert_array_equal(r.status, reference.status)
    with TileStore.open(tmp_path / "m.tiles", key, P.res) as st:
        r = run_map(P, FlipTile, "cpu", store=st)
        assert r.tiles_computed == 0 and r.pendulum_steps == 0
        np.testing.assert_array_equal(r.values, reference.values)


def test_store_tiling_wins(tmp_path):
    key = {"map": "flip", "params": P.to_dict()}
    with TileStore.open(tmp_path / "m.tiles", key, P.res, tile_size=12) as st:
        with pytest.raises(ValueError):
            run_map(P, FlipTile, "cpu", store=st, tile_size=16)


def test_a_failing_tile_stops_the_run_and_keeps_finished_tiles(tmp_path):
    key = {"map": "flip", "params": P.to_dict()}

    def factory(params, tile, device):
        if tile.index == 9:
            raise RuntimeError("tile 9 exploded")
        return FlipTile(params, tile, device)

    with TileStore.open(tmp_path / "m.tiles", key, P.res, tile_size=12) as st:
        with pytest.raises(RuntimeError, match="tile 9"):
            run_map(P, factory, "cpu", store=st, workers=1)
        assert 9 in {t.index for t in st.missing()} and 0 < st.n_done < 16
        # a rerun computes what is missing
        r = run_map(P, FlipTile, "cpu", store=st, keep_map=False)
        assert st.complete and r.tiles_computed == 16 - r.tiles_reused


def test_a_job_that_asks_for_shorter_launches_gets_them():
    """A job's ``launch_seconds`` (a refilling CUDA launch asks for short ones) caps the engine's
    launch length: many more, shorter launches, and the same map."""
    launches = {}

    def counting(wish):
        def factory(params, tile, device):
            job = FlipTile(params, tile, device)
            job.launch_seconds = wish
            step = job.step

            def counted(n):
                launches[wish] = launches.get(wish, 0) + 1
                return step(n)

            job.step = counted
            return job
        return factory

    a = run_map(P, counting(None), "cpu", tile_size=48, workers=1, launch_seconds=10.0)
    b = run_map(P, counting(1e-6), "cpu", tile_size=48, workers=1, launch_seconds=10.0)
    same(a, b)
    # 10 s launches: 16, 64, 256 steps then the rest (80 steps in all); 1 µs: 16 steps at most
    assert launches[None] <= 4 + 1 and launches[1e-6] >= P.n_steps // 16


def test_the_cpu_lanes_setting_reaches_the_kernels_and_is_validated(monkeypatch):
    """``DPWARP_CPU_LANES`` picks the lanes of kernels whose caller named none (the default
    suite runs with 1); an explicit choice wins; a bad value is refused, by the commands'
    start-up as a ParamError naming it."""
    from dpwarp import devices
    from dpwarp.grid import Tile
    from dpwarp.kernels.options import KernelOptions, cpu_lanes_setting
    from dpwarp.map_jobs import FlipTile
    from dpwarp.params import ParamError

    p = RunParams(res=8, t_max=1.0, dt=0.1)
    monkeypatch.setenv("DPWARP_CPU_LANES", "1")
    assert cpu_lanes_setting() == 1
    assert FlipTile(p, Tile(0, 0, 0, 8, 8), "cpu").kernels.options.lanes == 1
    assert FlipTile(p, Tile(0, 0, 0, 8, 8), "cpu", kernel=KernelOptions(lanes=4)).kernels.options.lanes == 4
    monkeypatch.setenv("DPWARP_CPU_LANES", "")
    assert cpu_lanes_setting() is None
    assert FlipTile(p, Tile(0, 0, 0, 8, 8), "cpu").kernels.options.lanes == 8  # rk4 float64: one 512-bit register
    for bad in ("0", "65", "two", "-1", "1.5"):
        monkeypatch.setenv("DPWARP_CPU_LANES", bad)
        with pytest.raises(ValueError, match="1 to 64"):
            cpu_lanes_setting()
        monkeypatch.setattr(devices, "_initialised", False)
        with pytest.raises(ParamError) as e:
            devices.init()
        assert e.value.option == "DPWARP_CPU_LANES"
    monkeypatch.setenv("DPWARP_CPU_LANES", "1")
    devices.init()
