#!/usr/bin/env python3
"""Cost of a reference-grade flip map, RK4 against the adaptive pairs. ``--help`` for options."""

import sys

from dpwarp.bench.adaptive import main

if __name__ == "__main__":
    sys.exit(main())
