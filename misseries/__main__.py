"""``python -m misseries``: the core demo (a few seconds).

Prints the seed-bias counterexample through the exact engine and the Fredholm problem with
every weighting (``examples/seed_bias.py`` and ``examples/fredholm.py`` print the same with
options).
"""

from misseries.demo import fredholm_table, seed_bias_table


def main() -> None:
    table, seed_expectation = seed_bias_table()
    print(table)
    print()
    print(fredholm_table(paths=50_000))
    print()
    print(f"seed_heuristic_expectation={seed_expectation:.10g}")


if __name__ == "__main__":
    main()
