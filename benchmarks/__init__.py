"""sonarcal's speed measured against baselines run in the same process (``python -m benchmarks``).

Each stage's module has ``run(quick: bool) -> dict`` returning its rate, its baseline's rate and
their ratio; ratios stay meaningful on shared, noisy machines where absolute figures do not.
"""
