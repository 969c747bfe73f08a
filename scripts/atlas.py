#!/usr/bin/env python3
"""Sensitivity atlas of the double pendulum. ``python scripts/atlas.py --help`` for options."""

import sys

from dpwarp.cli.atlas import entry

if __name__ == "__main__":
    sys.exit(entry())
