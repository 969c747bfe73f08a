"""A real headless browser for the tests: Debian's Chromium driven by Playwright.

``browser_page`` (a pytest fixture, registered in ``conftest.py``) yields a Playwright
``Page`` of a fresh context, and records every console message of level ``error`` and
every uncaught page error in ``page.console_errors`` (a list of str), so a test can
assert that a page ran clean.  Where Playwright or a Chromium binary is missing the
test is skipped with the reason; ``.ci/run`` installs both, so CI runs these tests.
Playwright's own browser download is not used: the Chromium of the system is
(``DPWARP_CHROMIUM`` or the first of ``chromium``, ``chromium-browser``,
``google-chrome`` on ``PATH``).
"""

from __future__ import annotations

import os
import shutil

import pytest

_CANDIDATES = ("chromium", "chromium-browser", "google-chrome")


def chromium_path() -> str | None:
    """Path of a Chromium executable, or None."""
    explicit = os.environ.get("DPWARP_CHROMIUM")
    if explicit:
        return explicit if os.path.exists(explicit) else None
    for name in _CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    return None


@pytest.fixture
def browser_page():
    """A Playwright page in headless Chromium; ``page.console_errors`` collects errors."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("Playwright is not installed (pip install playwright)")
    exe = chromium_path()
    if exe is None:
        pytest.skip("no Chromium executable found (apt-get install chromium, or set DPWARP_CHROMIUM)")
    with sync_playwright() as pw:
        # --no-sandbox: CI runs as root, where Chromium refuses its sandbox
        browser = pw.chromium.launch(executable_path=exe, headless=True, args=["--no-sandbox"])
        try:
            context = browser.new_context(viewport={"width": 1024, "height": 768})
            page = context.new_page()
            page.console_errors = []
            page.on("console", lambda m: page.console_errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: page.console_errors.append(str(e)))
            yield page
            context.close()
        finally:
            browser.close()


def tiles_settled(tile_px: int) -> str:
    """A JavaScript predicate for ``page.wait_for_function``: every tile of the explorer's
    current zoom level has its full pass (``tile_px`` pixels a side) drawn."""
    return f"""() => {{
  const m = window.dpExplore && window.dpExplore.map, lay = m && window.dpExplore.layer();
  if (!lay) return false;
  const z = m.getZoom();
  const tiles = Object.values(lay._tiles).filter((t) => t.coords.z === z);
  return tiles.length > 0 && tiles.every((t) => t.el.dataset.res === '{tile_px}');
}}"""
