"""dpwarp: integrate millions of double pendulums at once and turn them into chaos maps."""

__version__ = "0.1.0"
