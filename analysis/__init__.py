"""Analyses and diagnostics behind the write-ups (``reports/``, ``docs/``): scripts that hold truth and
estimates side by side, run from the repository root as ``python -m analysis.<name> ...``. Smoke tests
on tiny inputs: ``tests/test_scripts.py``.
"""
