"""Benchmarks (timings, not tests): one script per component, run from the repository root as
``python -m benchmarks.<name> ...`` (``--help`` lists each one's options). Each prints and writes
(``--json``) the machine block ``host`` (matmul GFLOP/s before and after, CPUs, load, date) and its
timings beside a measured floor (``versus_floor``: the floor in words, the ratio); the floor of each
is in its module docstring. Shared helpers (those two, writing the JSON and Markdown results) are in
:mod:`benchmarks.common`. Smoke tests on tiny inputs: ``tests/test_scripts.py``.
"""
