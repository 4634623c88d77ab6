"""Tests of the e2e (see the module docstrings)."""
