"""Shared fixtures: every kernel test runs on "cpu" and on each CUDA device present."""

import os
import sys

import pytest

# Maps are bitwise the same for any number of CPU lanes; one lane compiles each kernel
# variant in seconds where the SIMD lane kernels take 10 s to minutes, which is what lets the
# default suite finish on a machine with an empty kernel cache.  The lane kernels themselves
# are tested explicitly (their tests name their lanes) and under ``-m matrix`` with the
# product's defaults (DPWARP_CPU_LANES unset: run ``DPWARP_CPU_LANES= pytest -m matrix``).
os.environ.setdefault("DPWARP_CPU_LANES", "1")

from dpwarp import devices  # noqa: E402

devices.init()
_DEVICES = ["cpu"] + devices.cuda_devices()
if os.environ.get("DPWARP_TEST_DEVICES"):
    _DEVICES = os.environ["DPWARP_TEST_DEVICES"].split(",")


@pytest.fixture(params=_DEVICES)
def device(request):
    """A Warp device name: "cpu", then "cuda:0", "cuda:1" … where present."""
    return request.param


@pytest.fixture
def python_exe():
    return sys.executable


from browser_support import browser_page  # noqa: E402,F401  (fixture: a headless Chromium page)

if os.environ.get("DPWARP_COMPILE_LOG"):
    import compile_log

    compile_log.install(os.environ["DPWARP_COMPILE_LOG"])
    pytest_runtest_setup = compile_log.pytest_runtest_setup
    pytest_runtest_teardown = compile_log.pytest_runtest_teardown
