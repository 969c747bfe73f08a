"""Videos: frames equal the integrated states, files decode to the frames asked for, bad input is one line."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

av = pytest.importorskip("av", reason="videos need PyAV (pip install 'dpwarp[video]')")

from physics_reference import lagranges_rhs, reference_rhs  # noqa: E402

from dpwarp import trajectory  # noqa: E402
from dpwarp.animate import ArmsScene, FlipGrowth, FrameClock, GridMotion, render  # noqa: E402
from dpwarp.cli.animate import main  # noqa: E402
from dpwarp.flipmap import compute_flip_map  # noqa: E402
from dpwarp.grid import axes  # noqa: E402
from dpwarp.params import RunParams  # noqa: E402
from dpwarp.render import flip_time_image  # noqa: E402
from dpwarp.videofile import VideoError, VideoWriter, probe  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def torus_rgb_reference(th1, th2):
    """NumPy re-derivation of the frames' colour wheel (OKLab torus, sRGB), 8-bit RGB."""
    L = 0.66 + 0.17 * np.sin(th2)
    c = 0.095 + 0.05 * np.cos(th2)
    a, b = c * np.cos(th1), c * np.sin(th1)
    lms = np.stack([L + 0.3963377774 * a + 0.2158037573 * b,
                    L - 0.1055613458 * a - 0.0638541728 * b,
                    L - 0.0894841775 * a - 1.2914855480 * b], axis=-1) ** 3
    m = np.array([[4.0767416621, -3.3077115913, 0.2309699292],
                  [-1.2684380046, 2.6097574011, -0.3413193965],
                  [-0.0041960863, -0.7034186147, 1.7076147010]])
    lin = np.clip(lms @ m.T, 0.0, 1.0)
    srgb = np.where(lin <= 0.0031308, 12.92 * lin, 1.055 * lin ** (1 / 2.4) - 0.055)
    return np.floor(np.clip(srgb, 0, 1) * 255.0 + 0.5).astype(np.int32)


def initial_states(params):
    th1, th2 = axes(params)
    y0 = np.zeros((params.res, params.res, 4))
    y0[..., 0] = th1[None, :]
    y0[..., 1] = th2[:, None]
    y0[..., 2], y0[..., 3] = params.omega1, params.omega2
    return y0


class Tee:
    """A writer that keeps the frames it is given (and passes them to ``inner`` if any)."""

    def __init__(self, inner=None):
        self.inner, self.frames = inner, []

    def write(self, rgb):
        self.frames.append(rgb.copy())
        if self.inner is not None:
            self.inner.write(rgb)


def psnr(a, b):
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return 10 * np.log10(255.0 ** 2 / max(mse, 1e-12))


def test_frame_clock():
    c = FrameClock.make(10.0, 0.01, 61)
    assert c.steps_per_frame == 17 and c.h <= 0.01 and c.total_steps == 60 * 17
    assert c.time(0) == 0.0 and c.time(60) == pytest.approx(10.0, rel=1e-14)
    with pytest.raises(ValueError):
        FrameClock.make(10.0, 0.01, 1)


@pytest.mark.parametrize("kernel", ["fast", "plain"])
def test_grid_frames_are_the_integrated_states(device, kernel):
    """Frame i holds the grid at t_i: the same as dpwarp.trajectory and an independent SciPy
    integration of a few pixels, and its colours are the colour wheel of those states."""
    params = RunParams(res=24, t_max=3.0, dt=0.01, span1=2.8, span2=2.6, center1=0.1)
    clock = FrameClock.make(params.t_max, params.dt, 7)
    scene = GridMotion(params, clock, device, clock_label=False, key=False, kernel=kernel)
    y0 = initial_states(params)
    frames = scene.frames()
    rhs = reference_rhs(params.model, params.physical_constants())
    picks = [(0, 0), (5, 17), (23, 23), (12, 3)]
    times = [clock.time(i) for i in range(clock.frames)]
    sols = {rc: solve_ivp(rhs, (0.0, times[-1]), y0[rc], t_eval=times, rtol=1e-11, atol=1e-12, method="DOP853").y
            for rc in picks}
    for i in range(clock.frames):
        img = next(frames)
        t = clock.time(i)
        y = scene.states()
        # the engine's own array-in array-out integration, same step
        ref = trajectory.integrate(params.model, y0.reshape(-1, 4), t, clock.h, params.physical_constants(),
                                   device=device).reshape(y.shape) if i else y0
        np.testing.assert_allclose(y, ref, rtol=0, atol=1e-9)
        for r, c in picks:  # independent: SciPy on the symbolic equations, to RK4's error
            np.testing.assert_allclose(y[r, c], sols[r, c][:, i], rtol=0, atol=1e-5)
        expect = torus_rgb_reference(y[..., 0], y[..., 1])
        diff = np.abs(img.astype(np.int32) - expect)
        # the device reads a 256² table bilinearly: rarely one level off, a few levels only
        # where sRGB clipping bends the wheel (kernels/frames.py TORUS_LUT_SIZE)
        assert diff.max() <= 6 and (diff > 0).mean() < 0.02 and (diff > 1).mean() < 0.002, (i, diff.max())
    with pytest.raises(StopIteration):
        next(frames)


def test_video_decodes_to_the_frames(tmp_path):
    """The encoded file holds every frame, at the asked size, close to the frames rendered."""
    params = RunParams(res=32, t_max=4.0, dt=0.02)
    clock = FrameClock.make(params.t_max, params.dt, 12)
    for suffix, codec in ((".mp4", "h264"), (".webm", "vp9")):
        scene = GridMotion(params, clock, "cpu", size=(64, 48), clock_label=False, key=False)
        path = tmp_path / f"g{suffix}"
        with VideoWriter(path, 64, 48, 12) as w:
            tee = Tee(w)
            t = render(scene, tee)
        assert t.frames == 12 and t.integrate > 0 and t.encode > 0 and t.pendulum_steps == 32 * 32 * 11 * clock.steps_per_frame
        info, got = probe(path, keep=(0, 6, 11))
        assert (info.frames, info.width, info.height, info.codec, info.pix_fmt) == (12, 64, 48, codec, "yuv420p")
        assert info.fps == pytest.approx(12.0) and info.duration_s == pytest.approx(1.0, abs=0.1)
        for i, frame in got.items():
            # lossy (4:2:0 chroma, CRF): close to its own frame, and far closer than to the others
            own = psnr(frame, tee.frames[i])
            assert own > 25.0, (suffix, i, own)
            assert all(own > psnr(frame, tee.frames[j]) + 3.0 for j in (0, 6, 11) if j != i), (suffix, i)
        assert not list(tmp_path.glob(".*"))  # no temporary file left


def test_flip_growth_reveals_the_flip_map():
    params = RunParams(res=40, t_max=8.0, dt=0.02)
    r = compute_flip_map(params, "cpu")
    scene = FlipGrowth(params, 9, "cpu", flip_map=(r.values, r.status), flash=0.0, clock_label=False,
                       time_scale="linear")
    assert scene.times[0] == 0.0 and scene.times[-1] == 8.0
    frames = list(scene.frames())
    assert len(frames) == 9
    assert (frames[0] == 0).all()  # nothing has flipped at t = 0
    still = flip_time_image(r.values, params.t_max, "viridis", never_color=(0, 0, 0))[..., ::-1]
    # the last frame is the still map (log10 on the device vs NumPy: at most one table step)
    diff = np.abs(frames[-1].astype(np.int32) - still)
    assert (diff > 0).mean() < 0.005 and diff.max() <= 8
    # at clock t, exactly the pixels that flipped by t are lit
    t = scene.times[4]
    lit = frames[4].any(axis=-1)
    flipped = np.isfinite(r.values) & (r.values <= t)
    assert flipped.any() and not flipped.all()
    np.testing.assert_array_equal(lit, flipped)
    # a flash makes fresh flips white, then fades
    flash = FlipGrowth(params, 9, "cpu", flip_map=(r.values, r.status), flash=2.0, clock_label=False, time_scale="linear")
    fresh = np.isfinite(r.values) & (r.values <= t) & (r.values > t - 0.2)
    assert fresh.any()
    f4 = flash.raw_frame(t).astype(np.int32)
    assert (f4[fresh] >= frames[4][fresh]).all() and f4[fresh].mean() > frames[4][fresh].astype(np.int32).mean() + 40


def test_arms_follow_the_integration():
    params = RunParams(t_max=2.0, dt=0.01)
    clock = FrameClock.make(params.t_max, params.dt, 5)
    starts = [(2.0, 2.6), (-1.0, 0.5)]
    scene = ArmsScene(params, clock, starts, "cpu", size=(480, 240), delta0=1e-4, trail=1.0)
    frames = list(scene.frames())
    assert len(frames) == 5 and frames[0].shape == (240, 480, 3)
    y0 = np.array([[2.0, 2.6, 0, 0], [2.0 + 1e-4, 2.6, 0, 0], [-1.0, 0.5, 0, 0], [-1.0 + 1e-4, 0.5, 0, 0]])
    ref = trajectory.integrate(params.model, y0, clock.time(4), clock.h, params.physical_constants())
    np.testing.assert_allclose(scene.states(), ref, rtol=0, atol=1e-9)
    # the tip of the second panel's pendulum is drawn where its angles put it
    (_, _), (_, _), (tx, ty) = scene._points(ref[2], 1)
    patch = frames[-1][int(ty) - 2:int(ty) + 3, int(tx) - 2:int(tx) + 3].reshape(-1, 3)
    assert any(np.abs(p.astype(int) - (255, 150, 40)).max() < 40 for p in patch)


def test_arms_and_grid_of_a_triple_pendulum_follow_scipy(device):
    """n links: the arms scene draws n arms and the grid moves the plane's starts (the fixed
    angle kept), both against SciPy's DOP853 on the independent LagrangesMethod equations."""
    params = RunParams(model="triple", plane=(1, 3), fixed=(0.4,), res=8, t_max=1.0, dt=0.005, span1=2.0, span2=2.0)
    clock = FrameClock.make(params.t_max, params.dt, 3)
    f = lagranges_rhs(3, params.system_values())
    scene = ArmsScene(params, clock, [(2.0, -1.0)], device, size=(240, 240), delta0=1e-4, trail=0.5)
    frames = list(scene.frames())
    y0 = np.array([2.0, 0.4, -1.0, 0, 0, 0])
    ref = solve_ivp(f, (0.0, params.t_max), y0, rtol=1e-11, atol=1e-12, method="DOP853").y[:, -1]
    np.testing.assert_allclose(scene.states()[0], ref, rtol=0, atol=1e-6)
    pts = scene._points(ref, 0)
    assert len(pts) == 4  # pivot, two joints, tip
    tx, ty = pts[-1]
    patch = frames[-1][int(ty) - 2:int(ty) + 3, int(tx) - 2:int(tx) + 3].reshape(-1, 3)
    assert any(np.abs(p.astype(int) - (255, 150, 40)).max() < 40 for p in patch)
    grid = GridMotion(params, clock, device, clock_label=False, key=False)
    for _ in grid.frames():
        pass
    y = grid.states()
    xs, ys = axes(params)
    for r, c in [(0, 0), (3, 6), (7, 2)]:
        start = np.array([xs[c], 0.4, ys[r], 0, 0, 0])
        ref = solve_ivp(f, (0.0, params.t_max), start, rtol=1e-11, atol=1e-12, method="DOP853").y[:, -1]
        np.testing.assert_allclose(y[r, c], ref, rtol=0, atol=1e-6)


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, str(ROOT / "scripts" / "animate.py"), *args],
                          capture_output=True, text=True, cwd=cwd, timeout=300)


def test_cli_end_to_end(tmp_path):
    out = tmp_path / "v.mp4"
    r = run_cli("--res", "24", "--t-max", "2", "--fps", "10", "--seconds", "1.5", "--device", "cpu", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "frame" in r.stderr and "pendulum-steps/s" in r.stderr and "encode" in r.stderr
    info, _ = probe(out)
    assert (info.frames, info.width, info.height, info.codec) == (15, 24, 24, "h264")
    meta = json.loads((tmp_path / "v.mp4.json").read_text())
    assert meta["mode"] == "grid" and meta["video"]["frames"] == 15 and meta["params"]["res"] == 24
    assert meta["timings"]["integrate_s"] > 0 and meta["timings"]["pendulum_steps"] > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.mp4", "v.mp4.json"]


@pytest.mark.parametrize("mode", ["flip", "arms"])
def test_cli_modes(tmp_path, mode):
    out = tmp_path / "v.webm"
    extra = ["--twin", "1e-6", "--start", "1,2", "--start", "2,1"] if mode == "arms" else ["--time-scale", "linear"]
    assert main(["--mode", mode, "--res", "16", "--t-max", "3", "--fps", "8", "--seconds", "1", "--size", "96x64",
                 "--device", "cpu", "--quiet", "--out", str(out), *extra]) == 0
    info, _ = probe(out)
    assert (info.frames, info.width, info.height, info.codec) == (8, 96, 64, "vp9")


@pytest.mark.parametrize("args, option", [
    (["--res", "15"], "--res"),
    (["--size", "33x32"], "--size"),
    (["--fps", "0"], "--fps"),
    (["--seconds", "0.01"], "--seconds"),
    (["--out", "x.avi"], "--out"),
    (["--out", "/nonexistent/dir/x.mp4"], "--out"),
    (["--quality", "99"], "--quality"),
    (["--mode", "arms", "--start", "4,0"], "--start"),
    (["--twin", "-1"], "--twin"),
    (["--pending-color", "#12"], "--pending-color"),
    (["--device", "cuda:7"], "--device"),
])
def test_cli_bad_input_is_one_line(tmp_path, capsys, args, option):
    argv = ["--res", "16", "--t-max", "1", "--quiet", "--out", str(tmp_path / "v.mp4"), *args]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and option in err and "Traceback" not in err, err
    assert not list(tmp_path.iterdir())


def test_failed_render_leaves_no_file(tmp_path):
    class Broken:
        width = height = 16
        clock = FrameClock.make(1.0, 0.1, 4)

        def __init__(self):
            from dpwarp.animate import Timings

            self.timings = Timings()

        def frames(self):
            yield np.zeros((16, 16, 3), np.uint8)
            raise RuntimeError("device fault")

    with pytest.raises(RuntimeError, match="device fault"):
        with VideoWriter(tmp_path / "v.mp4", 16, 16, 10) as w:
            render(Broken(), w)
    assert not list(tmp_path.iterdir())
    with pytest.raises(VideoError, match="even"):
        VideoWriter(tmp_path / "v.mp4", 15, 16, 10)


PAGE = """<!doctype html><html><head><meta charset="utf-8"><link rel="icon" href="data:,"></head>
<body><video id="v" src="/{name}" muted playsinline preload="auto" width="320"></video></body></html>"""


@pytest.mark.parametrize("suffix", [".mp4", ".webm"])
def test_video_plays_in_the_browser(tmp_path, browser_page, suffix):
    """Chromium's <video> element loads the file, knows its size and length, and plays it."""
    import functools
    import http.server
    import threading

    name = "grid" + suffix
    assert main(["--res", "64", "--t-max", "4", "--fps", "15", "--seconds", "2", "--device", "cpu", "--quiet",
                 "--out", str(tmp_path / name)]) == 0
    (tmp_path / "index.html").write_text(PAGE.format(name=name))

    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *a):
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(Quiet, directory=str(tmp_path)))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        page = browser_page
        page.goto(f"http://127.0.0.1:{server.server_address[1]}/index.html")
        page.wait_for_function("document.getElementById('v').readyState >= 3", timeout=15000)
        state = page.evaluate("""async () => {
            const v = document.getElementById('v');
            const t0 = v.currentTime;
            await v.play();
            await new Promise(ok => setTimeout(ok, 600));
            return {ready: v.readyState, duration: v.duration, w: v.videoWidth, h: v.videoHeight,
                    t0: t0, t1: v.currentTime, error: v.error && v.error.message};
        }""")
    finally:
        server.shutdown()
        thread.join()
    assert state["error"] is None
    assert state["w"] == 64 and state["h"] == 64
    assert state["duration"] == pytest.approx(2.0, abs=0.1)
    assert state["t1"] > state["t0"] + 0.1, state
    assert page.console_errors == []


# outputs: checked before any work, committed all or nothing ------------------------------

TINY = ["--res", "16", "--t-max", "1", "--fps", "8", "--seconds", "1", "--device", "cpu", "--quiet"]


def _fd_path(fd):
    import os

    return os.readlink(f"/proc/self/fd/{fd}")


def _old_video(tmp_path):
    out = tmp_path / "v.mp4"
    assert main([*TINY, "--out", str(out)]) == 0
    return out, {p.name: p.read_bytes() for p in tmp_path.iterdir()}


def _no_temporaries(tmp_path):
    return not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_a_failed_sidecar_keeps_the_old_video_and_its_json(tmp_path, capsys, monkeypatch):
    """The video and its JSON are committed together: a full disk while the JSON is written,
    or a failed rename of it, leaves the older pair exactly as it was."""
    import errno
    import os

    from dpwarp import output

    out, old = _old_video(tmp_path)
    real_fsync = os.fsync

    def full(fd):
        if ".v.mp4.json.dpw-" in _fd_path(fd):
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_fsync(fd)

    monkeypatch.setattr(os, "fsync", full)
    capsys.readouterr()
    assert main([*TINY, "--t-max", "2", "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "No space left" in err and "Traceback" not in err, err
    monkeypatch.undo()
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == old and _no_temporaries(tmp_path)

    real_replace = output.os.replace

    def failing(src, dst, *a, **kw):
        if str(dst).endswith("v.mp4.json") and not str(src).endswith(".old.tmp"):
            raise OSError(errno.EIO, "Input/output error", str(dst))
        return real_replace(src, dst, *a, **kw)

    monkeypatch.setattr(output.os, "replace", failing)
    assert main([*TINY, "--t-max", "2", "--out", str(out)]) == 1
    assert "Input/output error" in capsys.readouterr().err
    monkeypatch.undo()
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == old and _no_temporaries(tmp_path)


@pytest.mark.parametrize("blocked", ["w.mp4", "w.mp4.json"])
def test_an_output_in_the_way_is_refused_before_any_work(tmp_path, capsys, monkeypatch, blocked):
    from dpwarp.cli import animate as cli

    (tmp_path / blocked).mkdir()
    built = []
    monkeypatch.setattr(cli, "GridMotion", lambda *a, **kw: built.append(a) or pytest.fail("work started"))
    assert main([*TINY, "--out", str(tmp_path / "w.mp4")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--out" in err and blocked in err, err
    assert not built and [p.name for p in tmp_path.iterdir()] == [blocked]


def test_more_steps_per_frame_than_the_kernels_count_are_refused(tmp_path, capsys):
    """2.4e9 steps between frames would wrap the kernels' 32-bit step count (every frame the
    same, and a JSON claiming 2.6e14 pendulum-steps): refused, naming --t-max."""
    from dpwarp import ParamError

    assert main(["--res", "16", "--t-max", "1e9", "--dt", "1e-3", "--quiet", "--out", str(tmp_path / "v.mp4")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--t-max" in err and "2147483647" in err, err
    assert not list(tmp_path.iterdir())
    params = RunParams(res=4, t_max=1e9, dt=1e-3)
    clock = FrameClock.make(params.t_max, params.dt, 300)
    assert clock.steps_per_frame > 2**31 - 1
    for make in (lambda: GridMotion(params, clock), lambda: ArmsScene(params, clock, [(1.0, 1.0)])):
        with pytest.raises(ParamError) as e:
            make()
        assert e.value.argument == "t_max"
    ok = FrameClock.make(2**31 - 1.0, 1.0, 2)  # exactly the most a frame can take
    assert ok.steps_per_frame == 2**31 - 1
    ok.check_steps()


def test_a_killed_runs_video_temporaries_are_removed(tmp_path):
    from dpwarp.output import temp_tag

    out = tmp_path / "v.mp4"
    tag = temp_tag(out)
    dead = int(Path("/proc/sys/kernel/pid_max").read_text()) + 1
    stale = [tmp_path / f".v.mp4.dpw-{tag}-{dead}-0000000a.tmp", tmp_path / f".v.mp4.json.dpw-{tag}-{dead}-0000000b.tmp"]
    live = tmp_path / f".v.mp4.dpw-{tag}-{__import__('os').getppid()}-0000000c.tmp"  # a run still going
    for p in stale + [live]:
        p.write_bytes(b"partial")
    assert main([*TINY, "--out", str(out)]) == 0
    assert not any(p.exists() for p in stale) and live.exists()
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith(".")) == ["v.mp4", "v.mp4.json"]


def test_the_video_writer_never_touches_the_process_umask(tmp_path, monkeypatch):
    import os

    old = os.umask(0o027)
    try:
        def forbidden(*a):
            raise AssertionError("os.umask called: it is process-wide")

        monkeypatch.setattr(os, "umask", forbidden)
        with VideoWriter(tmp_path / "v.mp4", 16, 16, 10) as w:
            for _ in range(3):
                w.write(np.zeros((16, 16, 3), np.uint8))
        assert (tmp_path / "v.mp4").stat().st_mode & 0o777 == 0o640
    finally:
        monkeypatch.undo()
        os.umask(old)


def test_interrupted_video_says_no_resume_and_leaves_no_file(tmp_path, capsys, monkeypatch):
    from dpwarp.cli import animate as cli

    def interrupted(*a, **kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "render", interrupted)
    assert main([*TINY, "--out", str(tmp_path / "v.mp4")]) == 130
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "interrupted" in err and "resume" not in err and "tiles" not in err, err
    assert not list(tmp_path.iterdir())


def test_an_empty_device_means_auto(tmp_path):
    assert main([*TINY[:-3], "--device", "", "--quiet", "--out", str(tmp_path / "v.mp4")]) == 0
    assert (tmp_path / "v.mp4").is_file()
