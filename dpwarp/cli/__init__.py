"""The ``dpwarp`` command: one entry point, one subcommand per tool.

``dpwarp SUBCOMMAND [options]`` (or ``python -m dpwarp SUBCOMMAND``) runs the function
named in :data:`COMMANDS`; ``dpwarp SUBCOMMAND --help`` lists its options.  Adding a
tool is one line in :data:`COMMANDS`: its name and ``"module:function"``, a function
``f(argv: list[str] | None) -> int``.  The one-line summary ``dpwarp --help`` shows is
the first line of that module's docstring, read without importing it, so the listing
stays quick (the tools themselves load Warp).
"""

from __future__ import annotations

import ast
import difflib
import importlib
import importlib.util
import sys

#: subcommand -> "module:function" (the function takes argv and returns the exit code)
COMMANDS: dict[str, str] = {
    "flipmap": "dpwarp.cli.flipmap:entry",
    "volume": "dpwarp.cli.volume:entry",
    "atlas": "dpwarp.cli.atlas:entry",
    "bench": "dpwarp.bench.cli:entry",
    "explore": "dpwarp.cli.explore:main",
    "animate": "dpwarp.cli.animate:main",
    "dimension": "dpwarp.cli.dimension:entry",
    "section": "dpwarp.cli.section:entry",
}

PROG = "dpwarp"
EXIT_USAGE = 2


def load(name: str):
    """The function behind subcommand ``name``."""
    module, _, func = COMMANDS[name].partition(":")
    return getattr(importlib.import_module(module), func)


def summary(name: str) -> str:
    """First line of the subcommand's module docstring (without importing the module)."""
    module = COMMANDS[name].partition(":")[0]
    try:
        spec = importlib.util.find_spec(module)
        with open(spec.origin, encoding="utf-8") as f:
            doc = ast.get_docstring(ast.parse(f.read())) or ""
    except (ImportError, AttributeError, OSError, SyntaxError, TypeError, ValueError):
        return ""
    line = doc.strip().split("\n\n")[0].replace("\n", " ")
    # docstrings open with "``name``: what it does"
    line = line.split(": ", 1)[1] if line.startswith("``") and ": " in line else line
    return line.split("; ")[0].split(". ")[0].rstrip(".").replace("``", "")


def usage() -> str:
    width = max(len(n) for n in COMMANDS)
    lines = [f"usage: {PROG} SUBCOMMAND [options]      ({PROG} SUBCOMMAND --help for its options)", "",
             "Double-pendulum chaos maps with NVIDIA Warp, on a CUDA GPU or the CPU.", "", "subcommands:"]
    for name in COMMANDS:
        lines.append(f"  {name:<{width}}  {summary(name)}")
    lines += ["", f"  {'--version':<{width}}  print the version", "",
              "'python -m dpwarp ...' is the same command."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run ``dpwarp SUBCOMMAND ...`` (``argv`` without the program name); returns the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(usage(), file=sys.stdout if argv else sys.stderr)
        return 0 if argv else EXIT_USAGE
    if argv[0] == "--version":
        from .. import __version__

        print(f"{PROG} {__version__}")
        return 0
    name = argv[0]
    if name not in COMMANDS:
        near = difflib.get_close_matches(name, COMMANDS, n=1)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        print(f"{PROG}: error: unknown subcommand {name!r}{hint} (choose from {', '.join(COMMANDS)}; see --help)",
              file=sys.stderr)
        return EXIT_USAGE
    from .common import run_cli

    return run_cli(f"{PROG} {name}", load(name), argv[1:])
