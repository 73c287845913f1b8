"""The seed's path-level heuristic is biased: THEORY.md's counterexample, exactly.

Two levels of two points, f = (1, 2), g = [[1, .5], [.2, 3]], I = 7.7; technique 1 uniform,
technique 2 with its own conditionals and survival; N = (1, 1). The exact engine enumerates
every path and prints, for every weighting, the exact expectation, bias and variance. The
code is misseries.demo.seed_bias_table. Last line: seed_heuristic_expectation=<value>.

    python examples/seed_bias.py
"""

from misseries.demo import seed_bias_table

if __name__ == "__main__":
    table, seed_expectation = seed_bias_table()
    print(table)
    print(f"seed_heuristic_expectation={seed_expectation:.10g}")
