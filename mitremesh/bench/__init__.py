"""Benchmark and test fixtures built on the public API (layer 8, above ``relight``).

Scripts under ``scripts/`` and the tests use these; the library itself does not.
"""
