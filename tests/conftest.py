"""Shared fixtures: every kernel test runs on "cpu" and on each CUDA device present."""

import os
import sys

import pytest

from dpwarp import devices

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
