"""Command-line front ends (scripts/ holds thin wrappers around these)."""
