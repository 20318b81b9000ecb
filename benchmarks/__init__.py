"""Benchmarks: modules with a ``run(quick: bool) -> dict`` function each."""
