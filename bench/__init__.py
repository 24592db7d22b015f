"""Benchmarks run by `safenav bench ...`; results are recorded in docs/BENCHMARKS.md."""
