#!/usr/bin/env python3
"""Interactive explorer of the chaos maps in a browser. ``python scripts/explore.py --help`` for options."""

import sys

from dpwarp.cli.explore import main

if __name__ == "__main__":
    sys.exit(main())
