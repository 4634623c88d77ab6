"""Tests of the runtime (see the module docstrings)."""
