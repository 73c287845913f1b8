"""A 1-D Fredholm equation with a known solution, two random-walk techniques, every weighting.

u(x) = 1 - 0.75 x + int_0^1 1.5 x y u(y) dy has the solution u = 1, so <1, u> = 1. Technique 0
walks uniformly and survives with probability 0.5; technique 1 starts from a histogram ~ f,
moves with x-dependent histogram transitions and survives with 0.7. For each weighting (and each
technique alone) the table gives the value, standard error, error against the truth, time and
efficiency 1 / (variance x seconds). The code is misseries.demo.fredholm_table.

    python examples/fredholm.py [--paths 200000] [--seed 1] [--fast]
"""

import argparse

from misseries.demo import fredholm_table

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--paths", type=int, default=200_000, help="paths per technique")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--fast", action="store_true", help="use the fused kernels (compiled per weighting)")
    args = parser.parse_args()
    print(fredholm_table(args.paths, args.seed, args.fast))
