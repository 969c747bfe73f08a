#!/usr/bin/env python3
"""Flip-time map of the double pendulum. ``python scripts/flipmap.py --help`` for options."""

import sys

from dpwarp.cli.flipmap import entry

if __name__ == "__main__":
    sys.exit(entry())
