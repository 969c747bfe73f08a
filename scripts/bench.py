#!/usr/bin/env python3
"""Throughput benchmark of dpwarp and its baselines. ``python scripts/bench.py --help`` for options."""

import sys

from dpwarp.bench.cli import entry

if __name__ == "__main__":
    sys.exit(entry())
