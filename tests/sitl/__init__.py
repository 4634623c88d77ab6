"""Tests of the sitl (see the module docstrings)."""
