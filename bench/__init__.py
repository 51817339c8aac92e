"""Benchmarks: ``make bench`` (``python -m bench.run``); results go to docs/benchmarks.md."""
