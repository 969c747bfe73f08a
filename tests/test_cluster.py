"""Dask: a real LocalCluster of 2 worker processes on 127.0.0.1 (CPU) computes the same map,
loses no tile when a worker is SIGKILLed mid-run, and drives the flipmap CLI."""

import os
import signal
import socket
import time
from pathlib import Path

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

from dpwarp.cli.flipmap import entry  # noqa: E402
from dpwarp.cluster import connect, run_map_dask  # noqa: E402
from dpwarp.engine import run_map  # noqa: E402
from dpwarp.flipmap import FlipTile  # noqa: E402
from dpwarp.params import ParamError, RunParams  # noqa: E402
from dpwarp.tilestore import TileStore  # noqa: E402

P = RunParams(res=64, t_max=100.0, dt=0.01)  # 64 tiles of 8², tens of ms each
TS = 8


@pytest.fixture(scope="module")
def cluster():
    from distributed import Client, LocalCluster

    c = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                     dashboard_address="127.0.0.1:0")
    client = Client(c)
    yield c, client
    client.close()
    c.close()


@pytest.fixture(scope="module")
def reference():
    return run_map(P, FlipTile, "cpu", tile_size=TS)


def test_cluster_map_equals_single_process_map(cluster, reference):
    _, client = cluster
    where = []
    r = run_map_dask(P, FlipTile, client, "cpu", tile_size=TS, on_tile=lambda t, res, w: where.append(w))
    np.testing.assert_array_equal(r.values, reference.values)
    np.testing.assert_array_equal(r.status, reference.status)
    assert r.pendulum_steps == reference.pendulum_steps and r.tiles_computed == 64
    pids = {int(w.split(" pid ")[1].split()[0]) for w in where}
    assert pids <= set(client.run(os.getpid).values()) and os.getpid() not in pids


def test_killed_worker_loses_no_tile(cluster, reference, tmp_path):
    _, client = cluster
    key = {"map": "flip_time", "params": P.to_dict()}
    state = {"done": 0, "lost": None, "pid": None}
    where = {}

    def on_tile(tile, result, w):
        where[tile.index] = int(w.split(" pid ")[1].split()[0])
        state["done"] += 1
        if state["done"] >= 6 and state["lost"] is None:
            # SIGKILL a worker that has tiles assigned right now (the first moment one has)
            pids = client.run(os.getpid)
            busy = {addr: keys for addr, keys in client.processing().items() if keys}
            if not busy:
                return
            addr = sorted(busy)[0]
            state["lost"] = {int(str(k).rsplit("-", 1)[1]) for k in busy[addr]}
            state["pid"] = pids[addr]
            os.kill(pids[addr], signal.SIGKILL)

    with TileStore.open(tmp_path / "m.tiles", key, P.res, tile_size=TS) as st:
        r = run_map_dask(P, FlipTile, client, "cpu", store=st, on_tile=on_tile, window=6)
        assert st.complete and r.tiles_computed == 64
        for t in st.tiles:
            v, s, _ = st.load(t.index)
            rs, cs = t.slices
            np.testing.assert_array_equal(v, reference.values[rs, cs])
            np.testing.assert_array_equal(s, reference.status[rs, cs])
    assert state["lost"], "the killed worker had no task"
    # every tile that was on the killed worker was computed again elsewhere
    assert all(where[i] != state["pid"] for i in state["lost"])
    # the nanny replaced the worker: the cluster is whole again for the next test
    t0 = time.monotonic()
    while len(client.nthreads()) < 2 and time.monotonic() - t0 < 60:
        time.sleep(0.1)
    assert state["pid"] not in client.run(os.getpid).values()


CLI = ["--res", "40", "--tile", "8", "--t-max", "30", "--dt", "0.02", "--device", "cpu", "--quiet"]


def outputs(prefix):
    return {ext: Path(str(prefix) + ext).read_bytes() for ext in (".npy", ".png")}


def test_cli_scheduler_and_local_workers_give_the_same_files(cluster, tmp_path):
    c, _ = cluster
    assert entry([*CLI, "--out", str(tmp_path / "threads")]) == 0
    assert entry([*CLI, "--out", str(tmp_path / "sched"), "--scheduler", c.scheduler_address]) == 0
    assert entry([*CLI, "--out", str(tmp_path / "local"), "--workers", "2"]) == 0
    ref = outputs(tmp_path / "threads")
    assert outputs(tmp_path / "sched") == ref and outputs(tmp_path / "local") == ref
    import json

    meta = json.loads((tmp_path / "sched.json").read_text())
    assert meta["tiles"]["dask_scheduler"] == c.scheduler_address and meta["tiles"]["computed_this_run"] == 15  # the top half's: the rest mirrored
    assert all(" pid " in w for w in meta["tiles"]["ran_on"])


@pytest.mark.parametrize("args, option", [
    (["--scheduler", "nonsense"], "--scheduler"),
    (["--scheduler", "tcp://127.0.0.1:1", "--workers", "2"], "--workers"),
    (["--workers", "0"], "--workers"),
])
def test_bad_cluster_options(args, option, tmp_path, capsys):
    assert entry([*CLI, *args, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and option in err
    assert list(tmp_path.iterdir()) == []


def test_unreachable_scheduler_is_a_clean_error():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there now
    with pytest.raises(ParamError) as e:
        with connect(f"tcp://127.0.0.1:{port}", timeout=1):
            pass
    assert e.value.option == "--scheduler" and "cannot reach" in e.value.message
