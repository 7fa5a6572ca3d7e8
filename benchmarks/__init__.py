"""Solver and throughput benchmarks of cbf-gym (reported, never asserted; not part of the package)."""
