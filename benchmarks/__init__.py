"""Benchmarks (timings, not tests): one script per component, run from the repository root as
``python -m benchmarks.<name> ...`` (``--help`` lists each one's options). Shared helpers (the matmul
throughput every timing is reported beside, writing the JSON and Markdown results) are in
:mod:`benchmarks.common`. Smoke tests on tiny inputs: ``tests/test_scripts.py``.
"""
