"""Paths as arrays: everything the variance functional needs to know about a problem.

A :class:`PathTable` holds a set of paths ``z_m`` (enumerated exactly, or drawn as a
pilot), and for each path

* ``contributions[m, j]``: the term values ``L_j(z_m)`` (zero beyond the path's length),
* ``prefix_pdf[i, m, j]``: every technique's prefix density ``P_ij(z_m)``,
* ``path_weight[i, m]``: quadrature weights ``a_im`` such that an expectation under
  technique ``i`` is ``E_i[h] = sum_m a_im h(z_m)``.

For an exact enumeration ``a_im`` is the probability that technique ``i`` draws path
``z_m`` (its full path density, termination included). For a pilot of ``M`` paths drawn
from a density ``q`` it is ``T_i(z_m) / (M q(z_m))``: the reweighting of pilot paths to
technique ``i`` (docs/allocation.md, eq. (A.4)). Nothing here knows how the paths were
made, so a renderer can fill a table from its own pilot just as well as the core can.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PILOT_SOURCES = ("exact", "mixture", "technique")


@dataclass(frozen=True)
class PathTable:
    """Paths with their term values, prefix densities and per-technique quadrature weights.

    Parameters
    ----------
    contributions : array (M, J)
        ``L_j(z_m)``; zero for levels beyond the path's length.
    prefix_pdf : array (n, M, J)
        ``P_ij(z_m)``; entries beyond a path's length are ignored.
    path_weight : array (n, M)
        ``a_im``, the weight of path ``m`` in an expectation under technique ``i``.
    source : str
        ``"exact"``, ``"mixture"`` or ``"technique"``: how the paths were obtained.
    source_technique : int or None
        For ``source="technique"``, the index of the pilot technique.
    lengths : array of int (M,), optional
        Levels of each path (the core's ``PathBatch.length``); ``J`` for all by default.
    pilot_counts : array of int (n,), optional
        For a pilot, how many of its paths each technique drew, stacked technique 0's
        first (:meth:`from_pilot` sets it); ``None`` for an exact table. With it the
        pilot is also an estimate of the series (:mod:`~misseries.allocation.pilot_reuse`).
    """

    contributions: np.ndarray
    prefix_pdf: np.ndarray
    path_weight: np.ndarray
    source: str = "exact"
    source_technique: int | None = None
    lengths: np.ndarray | None = None
    pilot_counts: np.ndarray | None = None

    def __post_init__(self) -> None:
        contributions = _as_float_array(self.contributions, "contributions", ndim=2)
        prefix_pdf = _as_float_array(self.prefix_pdf, "prefix_pdf", ndim=3)
        path_weight = _as_float_array(self.path_weight, "path_weight", ndim=2)
        n, m, j = prefix_pdf.shape
        if contributions.shape != (m, j):
            raise ValueError(
                f"contributions: expected shape {(m, j)} to match prefix_pdf {prefix_pdf.shape}, "
                f"got {contributions.shape}"
            )
        if path_weight.shape != (n, m):
            raise ValueError(
                f"path_weight: expected shape {(n, m)} (techniques, paths), got {path_weight.shape}"
            )
        if n < 1 or m < 1 or j < 1:
            raise ValueError(f"prefix_pdf: expected at least one technique, path and level, got {prefix_pdf.shape}")
        if np.any(prefix_pdf < 0):
            raise ValueError("prefix_pdf: densities must be non-negative")
        if np.any(path_weight < 0):
            raise ValueError("path_weight: quadrature weights must be non-negative")
        if self.source not in PILOT_SOURCES:
            raise ValueError(f"source: expected one of {PILOT_SOURCES}, got {self.source!r}")
        if (self.source == "technique") != (self.source_technique is not None):
            raise ValueError("source_technique: give it exactly when source is 'technique'")
        if self.source_technique is not None and not 0 <= self.source_technique < n:
            raise ValueError(f"source_technique: expected an index in [0, {n}), got {self.source_technique}")
        drawn = path_weight > 0
        if np.any(drawn[:, :, None] & (prefix_pdf == 0) & (contributions[None] != 0)):
            raise ValueError(
                "prefix_pdf: a technique has positive path weight on a path whose prefix density "
                "is zero at a level with a non-zero contribution"
            )
        if self.lengths is None:
            lengths = np.full(m, j, dtype=np.int64)
        else:
            lengths = np.asarray(self.lengths)
            if lengths.shape != (m,) or lengths.dtype.kind not in "iu" or np.any(lengths < 0) or np.any(lengths > j):
                raise ValueError(f"lengths: expected {m} integers in [0, {j}], got shape {lengths.shape}")
            if np.any(contributions[np.arange(j)[None, :] >= lengths[:, None]] != 0):
                raise ValueError("contributions: expected zeros beyond each path's length")
        object.__setattr__(self, "lengths", lengths.astype(np.int64))
        if self.pilot_counts is not None:
            counts = np.asarray(self.pilot_counts)
            if counts.shape != (n,) or counts.dtype.kind not in "iu" or np.any(counts < 0) or counts.sum() != m:
                raise ValueError(
                    f"pilot_counts: expected {n} non-negative integers summing to the {m} paths, got {self.pilot_counts}"
                )
            object.__setattr__(self, "pilot_counts", counts.astype(np.int64))
        object.__setattr__(self, "contributions", contributions)
        object.__setattr__(self, "prefix_pdf", prefix_pdf)
        object.__setattr__(self, "path_weight", path_weight)

    @property
    def technique_count(self) -> int:
        """Number of techniques ``n``."""
        return self.prefix_pdf.shape[0]

    @property
    def path_count(self) -> int:
        """Number of paths ``M`` in the table."""
        return self.prefix_pdf.shape[1]

    @property
    def level_count(self) -> int:
        """Number of levels ``J`` (the longest path)."""
        return self.prefix_pdf.shape[2]

    @property
    def owners(self) -> np.ndarray | None:
        """The technique that drew each pilot path (``None`` for an exact table)."""
        if self.pilot_counts is None:
            return None
        return np.repeat(np.arange(self.technique_count), self.pilot_counts)

    def describe_source(self) -> str:
        """How the paths were obtained, in words (for result tables)."""
        if self.source == "technique":
            return f"pilot from technique {self.source_technique}"
        if self.source == "mixture":
            return "pilot from the mixture of all techniques"
        return "exact enumeration"

    @classmethod
    def single_integral(cls, integrand, pdf, path_weight, source="exact", source_technique=None):
        """Table of a single integral: ``integrand[m] = l(z_m)``, ``pdf[i, m] = p_i(z_m)``."""
        integrand = _as_float_array(integrand, "integrand", ndim=1)
        pdf = _as_float_array(pdf, "pdf", ndim=2)
        return cls(integrand[:, None], pdf[:, :, None], path_weight, source, source_technique)

    @classmethod
    def from_pilot(cls, contributions, prefix_pdf, path_pdf, pilot_counts, lengths=None):
        """Table of a pilot drawn from techniques with fixed counts.

        ``pilot_counts[k]`` paths were drawn from technique ``k`` (all paths stacked in
        one array, technique 0's first); ``path_pdf[i, m]`` is technique ``i``'s full path
        density ``T_i(z_m)``, termination included. The pilot density is the mixture
        ``q = sum_k (M_k / M) T_k``, which stays an unbiased quadrature with deterministic
        counts (it is the balance-heuristic estimator); a single non-zero count is a pilot
        from one technique, as in the seed.
        """
        path_pdf = _as_float_array(path_pdf, "path_pdf", ndim=2)
        counts = np.asarray(pilot_counts, dtype=np.int64)
        if counts.ndim != 1 or counts.shape[0] != path_pdf.shape[0] or np.any(counts < 0) or counts.sum() < 1:
            raise ValueError(
                f"pilot_counts: expected {path_pdf.shape[0]} non-negative counts with a positive sum, got {pilot_counts}"
            )
        total = int(counts.sum())
        if path_pdf.shape[1] != total:
            raise ValueError(f"path_pdf: expected {total} paths (the sum of pilot_counts), got {path_pdf.shape[1]}")
        mixture_pdf = (counts[:, None] / total * path_pdf).sum(axis=0)
        if np.any(mixture_pdf <= 0):
            raise ValueError("path_pdf: a pilot path has zero density under the pilot mixture")
        path_weight = path_pdf / (total * mixture_pdf)
        drawn_by = np.flatnonzero(counts)
        if drawn_by.size == 1:
            return cls(contributions, prefix_pdf, path_weight, "technique", int(drawn_by[0]), lengths, counts)
        return cls(contributions, prefix_pdf, path_weight, "mixture", None, lengths, counts)


def _as_float_array(value, name: str, ndim: int) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64)
    if array.ndim != ndim:
        raise ValueError(f"{name}: expected a {ndim}-d array, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name}: contains NaN or Inf")
    return array
