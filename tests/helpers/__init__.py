"""Helpers shared by the tests and the benchmarks (importable as ``helpers`` with ``tests/`` on the path)."""
