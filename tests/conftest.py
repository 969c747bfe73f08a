"""Shared fixtures: every kernel test runs on "cpu" and on each CUDA device present."""

import os
import sys

import pytest

# Maps are bitwise the same for any number of CPU lanes; one lane compiles each kernel
# variant in seconds where the SIMD lane kernels take 10 s to minutes, which is what lets the
# default suite finish on a machine with an empty kernel cache.  The default suite names the
# lanes where it tests them; a run that selects the variant matrix (``-m matrix``) runs
# with the product's own lanes (DPWARP_CPU_LANES unset), so every kind × solver ×
# precision is checked on the SIMD lane kernels too.  (Set in pytest_configure, which runs in
# every pytest-xdist worker too, before any kernel is built.)


def _selects_matrix(markexpr: str) -> bool:
    return "matrix" in markexpr and "not matrix" not in markexpr


def pytest_configure(config):
    if not _selects_matrix(config.getoption("markexpr") or ""):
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

_COMPILE_LOG = None
if os.environ.get("DPWARP_COMPILE_LOG"):
    import compile_log as _COMPILE_LOG

    _COMPILE_LOG.install(os.environ["DPWARP_COMPILE_LOG"])


def pytest_addoption(parser):
    parser.addoption("--time-budget", type=float, default=None, metavar="SECONDS",
                     help="skip the tests that would start after SECONDS of this session (CI runs the variant "
                          "matrix this way: as much of it as its time allows)")


def pytest_sessionstart(session):
    import time

    session.config._dpwarp_t0 = time.monotonic()


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    import time

    budget = item.config.getoption("--time-budget")
    if budget is not None and time.monotonic() - item.config._dpwarp_t0 > budget:
        pytest.skip(f"the session's time budget of {budget:g} s is spent")
    if _COMPILE_LOG is not None:
        _COMPILE_LOG.pytest_runtest_setup(item)


def pytest_runtest_teardown(item):
    if _COMPILE_LOG is not None:
        _COMPILE_LOG.pytest_runtest_teardown(item)
