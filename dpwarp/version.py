"""The version of this copy of dpwarp (a module of its own, so that any layer may read it)."""

from __future__ import annotations


def _version() -> str:
    """The version of this copy: from pyproject.toml in a source checkout (run with
    PYTHONPATH), else from the installed package's metadata."""
    from pathlib import Path

    source = Path(__file__).resolve().parent.parent / "pyproject.toml"
    if source.is_file():
        import re

        m = re.search(r'(?ms)^\[project\]$.*?^version\s*=\s*"([^"]+)"', source.read_text(encoding="utf-8"))
        if m and re.search(r'(?m)^name\s*=\s*"dpwarp"', source.read_text(encoding="utf-8")):
            return m.group(1)
    from importlib import metadata

    try:
        return metadata.version("dpwarp")
    except metadata.PackageNotFoundError:
        return "0+unknown"


__version__ = _version()
