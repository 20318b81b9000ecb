"""Benchmarks: each module has ``run(quick: bool) -> dict`` that measures and prints its figures."""
