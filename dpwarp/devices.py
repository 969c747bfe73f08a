"""Warp start-up and device choice."""

from __future__ import annotations

import contextlib
import io
import os
import sys

import warp as wp

from .kernels.options import cpu_lanes_setting
from .params import ParamError

_initialised = False


class DeviceError(ValueError):
    """An unknown or unavailable device was asked for."""


def init() -> None:
    """Initialise Warp once, quietly (no banner; the missing-driver note is dropped on CPU-only hosts)."""
    global _initialised
    if _initialised:
        return
    try:
        cpu_lanes_setting()
    except ValueError as e:
        raise ParamError("DPWARP_CPU_LANES", str(e)) from None
    wp.config.log_level = int(os.environ.get("DPWARP_WARP_LOG_LEVEL", "30"))
    wp.config.verbose = False
    # The native library writes "could not find the CUDA driver" to fd 2 on CPU-only hosts;
    # that is expected here, and dpwarp reports the device it picks itself.
    with _quiet_fd2():
        wp.init()
    _initialised = True


@contextlib.contextmanager
def _quiet_fd2():
    if os.environ.get("DPWARP_SHOW_WARP_INIT"):
        yield
        return
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, io.UnsupportedOperation, ValueError):
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


def cuda_devices() -> list[str]:
    init()
    return [str(d) for d in wp.get_cuda_devices()]


def resolve(name: str | None) -> list[str]:
    """Device names for ``name``: ``auto`` (first CUDA device, else ``cpu``), ``cpu``,
    ``cuda`` (= ``cuda:0``), ``cuda:N``, ``all`` (every CUDA device, else ``cpu``), or a
    comma-separated list of these."""
    init()
    name = (name or "auto").strip()
    cuda = cuda_devices()
    out: list[str] = []
    for part in name.split(","):
        part = part.strip()
        if part == "auto":
            out.append(cuda[0] if cuda else "cpu")
        elif part == "all":
            out.extend(cuda or ["cpu"])
        elif part == "cpu":
            out.append("cpu")
        elif part == "cuda" or part.startswith("cuda:"):
            want = "cuda:0" if part == "cuda" else part
            if want not in cuda:
                have = ", ".join(cuda) if cuda else "none on this machine"
                raise DeviceError(f"unknown device {part!r}; CUDA devices: {have}")
            out.append(want)
        else:
            raise DeviceError(f"unknown device {part!r}; use auto, cpu, cuda, cuda:N, all or a comma list")
    if len(set(out)) != len(out):
        raise DeviceError(f"device {name!r} names a device twice")
    return out


def describe(device: str) -> str:
    """Human-readable name, e.g. ``cuda:0 (NVIDIA H100 80GB HBM3)`` or ``cpu (8 threads)``."""
    init()
    d = wp.get_device(device)
    if d.is_cuda:
        return f"{device} ({d.name})"
    return f"cpu ({os.cpu_count()} cores)"
