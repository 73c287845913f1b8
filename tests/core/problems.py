"""Problems shared by the core tests (the library's reference problems)."""

from misseries.problems import fredholm_problem as fredholm
from misseries.problems import seed_counterexample as counterexample

__all__ = ["counterexample", "fredholm"]
