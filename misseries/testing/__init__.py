"""Public tools to test estimators and techniques: what the project's own tests use.

* :func:`assert_unbiased` -- exact unbiasedness on discrete problems (exact engine);
* :func:`assert_z_test`, :func:`z_threshold` -- statistical check for continuous problems;
* :func:`chi2_test` -- a sampler against its density (:mod:`misseries.testing.chi2`);
* :mod:`misseries.testing.strategies` -- hypothesis strategies (import it explicitly; it
  needs hypothesis);
* :class:`TechniqueContract` -- the contract tests every technique must pass.
"""

from misseries.testing.chi2 import ChiSquareResult, PlanarDomain, SphericalDomain, chi2_test, sidak_alpha
from misseries.testing.contract import TechniqueContract
from misseries.testing.unbiased import assert_unbiased, assert_z_test, z_threshold

__all__ = [
    "ChiSquareResult", "PlanarDomain", "SphericalDomain", "TechniqueContract", "assert_unbiased",
    "assert_z_test", "chi2_test", "sidak_alpha", "z_threshold",
]
