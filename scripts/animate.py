#!/usr/bin/env python3
"""Videos of the double pendulum (grid moving, flip map growing, arms). ``python scripts/animate.py --help``."""

import sys

from dpwarp.cli.animate import main

if __name__ == "__main__":
    sys.exit(main())
