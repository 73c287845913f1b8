"""The technique protocol: a sampling technique is a modified density with Dirac termination.

Technique ``i`` builds a path level by level: at level ``k`` it continues with probability
``s_ik(x_<k)`` and then draws ``x_k ~ p_ik(. | x_<k)`` (docs/theory.md eq. 2.1). MIS needs
more than sampling: the prefix densities ``P_ij = prod_{k<=j} s_ik p_ik`` (eq. 2.2) of paths
that *other* techniques drew. The calling protocol of :class:`Technique`:

1. ``technique.depth`` (``None``: unbounded) and ``technique.domain(j)`` must match the series
   (:func:`check_compatible`); ``technique.delta_levels`` names the levels whose conditional
   is a Dirac delta (their factor in ``P_ij`` is a probability, not a density);
2. ``technique.sample(n, rng)`` -> :class:`~misseries.paths.PathBatch` of ``n`` paths; the same
   generator state gives the same paths;
3. ``technique.prefix_pdf(batch)`` -> ``P[n, J]``: ``P_ij`` of every prefix of every path of
   ``batch``, whoever drew it; zero beyond each path's length; finite and non-negative;
4. ``technique.stop_prob(batch)`` -> ``[n]``: the probability ``1 - s_i,K+1`` of stopping right
   after the path's last level ``K`` (1 when ``K`` is the technique's depth); the probability
   of the complete path is ``q_i = P_iK * stop`` (eq. 2.3).

The functions below check what a technique returns (:func:`checked_prefix_pdf`), evaluate
every technique on the same paths (:func:`prefix_pdfs`, :func:`path_probabilities`) and
draw from a mixture of techniques (:class:`Mixture`), which allocation pilots use.
"""

from __future__ import annotations

from typing import Protocol, Sequence, runtime_checkable

import numpy as np

from misseries.paths import PathBatch, concatenate
from misseries.rng import as_generator


@runtime_checkable
class Technique(Protocol):
    """A sampling technique; see the module docstring for the calling protocol."""

    depth: int | None
    delta_levels: frozenset

    def domain(self, level: int):
        """The domain of level ``level`` (1-based)."""

    def sample(self, n: int, rng) -> PathBatch:
        """``n`` paths drawn with generator ``rng``."""

    def prefix_pdf(self, batch: PathBatch) -> np.ndarray:
        """``P[n, J]``: the prefix densities of eq. (2.2) along ``batch``."""

    def stop_prob(self, batch: PathBatch) -> np.ndarray:
        """``[n]``: probability of stopping right after each path's last level."""


def _name(technique, index=None) -> str:
    label = type(technique).__name__
    return label if index is None else f"techniques[{index}] ({label})"


def check_compatible(series, techniques: Sequence) -> None:
    """Raise ``ValueError`` unless every technique's levels match the series' levels."""
    if not techniques:
        raise ValueError("techniques: need at least one technique")
    for i, technique in enumerate(techniques):
        name = _name(technique, i)
        if not isinstance(technique, Technique):
            raise ValueError(f"{name} does not follow the Technique protocol (depth, delta_levels, domain, sample, prefix_pdf, stop_prob)")
        if series.depth is not None:
            if technique.depth is None:
                raise ValueError(f"{name} is unbounded but the series has depth {series.depth}")
            if technique.depth > series.depth:
                raise ValueError(f"{name} has depth {technique.depth} but the series only {series.depth}")
        levels = technique.depth if technique.depth is not None else (series.depth or 2)
        for level in range(1, levels + 1):
            if technique.domain(level) != series.domain(level):
                raise ValueError(
                    f"{name}: level {level} has domain {technique.domain(level)}, the series {series.domain(level)}"
                )


def _validate_pdf(pdf: np.ndarray, batch: PathBatch, name: str) -> None:
    from misseries.kernels.checks import NEGATIVE, NON_FINITE, check_levels

    code = check_levels(pdf, batch.length, True)
    if code == NON_FINITE:
        raise ValueError(f"{name}.prefix_pdf returned non-finite densities")
    if code == NEGATIVE:
        raise ValueError(f"{name}.prefix_pdf returned negative densities")


def _raw_pdf(technique, batch: PathBatch, name: str) -> np.ndarray:
    pdf = np.asarray(technique.prefix_pdf(batch))
    if pdf.shape != (batch.n, batch.depth):
        raise ValueError(f"{name}.prefix_pdf must return shape {(batch.n, batch.depth)}, got {pdf.shape}")
    return pdf


def checked_prefix_pdf(technique, batch: PathBatch, name: str | None = None) -> np.ndarray:
    """``technique.prefix_pdf(batch)`` after checking shape, sign and finiteness on existing levels."""
    name = name or _name(technique)
    pdf = np.require(_raw_pdf(technique, batch, name), dtype=float, requirements=["C", "W"])
    _validate_pdf(pdf, batch, name)
    return pdf


def checked_stop_prob(technique, batch: PathBatch, name: str | None = None) -> np.ndarray:
    """``technique.stop_prob(batch)`` after checking that it is a probability per path."""
    name = name or _name(technique)
    stop = np.asarray(technique.stop_prob(batch), dtype=float)
    if stop.shape != (batch.n,):
        raise ValueError(f"{name}.stop_prob must return shape {(batch.n,)}, got {stop.shape}")
    if not np.all((stop >= 0.0) & (stop <= 1.0)):
        raise ValueError(f"{name}.stop_prob must lie in [0, 1]")
    return stop


def _delta_mismatch(technique, reference, depth: int) -> np.ndarray:
    """``mismatch[j]``: the two techniques' delta levels differ somewhere among ``1..j+1``."""
    differing = frozenset(technique.delta_levels) ^ frozenset(reference.delta_levels)
    first = min(differing) if differing else depth + 1
    return np.arange(1, depth + 1) >= first


def prefix_pdfs(techniques: Sequence, batch: PathBatch, drawn_by: int | None = None) -> np.ndarray:
    """``P[k, n, J]``: every technique's prefix densities on the same paths.

    With ``drawn_by`` (the index of the technique that drew ``batch``), a technique whose
    delta levels among ``1..j`` differ from the drawer's gets ``P_kj = 0``: its density is
    with respect to another measure, so it cannot have produced that prefix (eq. 2.4).
    """
    pdfs = np.empty((len(techniques), batch.n, batch.depth))
    for i, technique in enumerate(techniques):
        pdfs[i] = _raw_pdf(technique, batch, _name(technique, i))
        _validate_pdf(pdfs[i], batch, _name(technique, i))
    if drawn_by is not None and any(t.delta_levels for t in techniques):
        for k, technique in enumerate(techniques):
            pdfs[k, :, _delta_mismatch(technique, techniques[drawn_by], batch.depth)] = 0.0
    return pdfs


def _last_prefix(pdfs: np.ndarray, batch: PathBatch) -> np.ndarray:
    """``pdfs[k, a, K_a - 1]`` of every path, 1 for empty paths."""
    if batch.depth == 0:
        return np.ones(pdfs.shape[:2])
    last = np.maximum(batch.length - 1, 0)
    return np.where(batch.length > 0, pdfs[:, np.arange(batch.n), last], 1.0)


def path_probabilities(techniques: Sequence, batch: PathBatch, pdfs: np.ndarray | None = None) -> np.ndarray:
    """``q[k, n]``: the probability (density) of each complete path under each technique (eq. 2.3)."""
    if pdfs is None:
        pdfs = prefix_pdfs(techniques, batch)
    prefix = _last_prefix(pdfs, batch)
    stops = np.stack([checked_stop_prob(t, batch, _name(t, i)) for i, t in enumerate(techniques)])
    return prefix * stops


class Mixture:
    """Technique ``k`` chosen with probability ``shares[k]`` per path, then followed to the end.

    Its prefix density is ``sum_k shares[k] P_kj`` (eq. 2.5). The techniques must agree on
    their levels and delta levels. :meth:`sample_labeled` also says who drew each path, which
    is what a pilot for allocation needs.
    """

    def __init__(self, techniques: Sequence, shares: Sequence[float] | None = None):
        if not techniques:
            raise ValueError("Mixture: need at least one technique")
        shares = np.full(len(techniques), 1.0 / len(techniques)) if shares is None else np.asarray(shares, float)
        if shares.shape != (len(techniques),) or not np.all(np.isfinite(shares)) or np.any(shares < 0):
            raise ValueError(f"Mixture: shares must be {len(techniques)} non-negative numbers, got {shares}")
        if not abs(shares.sum() - 1.0) < 1e-12:
            raise ValueError(f"Mixture: shares must sum to 1, got {shares.sum()}")
        if len({frozenset(t.delta_levels) for t in techniques}) != 1:
            raise ValueError("Mixture: the techniques must declare the same delta levels")
        depths = [t.depth for t in techniques]
        self.techniques = list(techniques)
        self.shares = shares
        self.depth = None if None in depths else max(depths)
        self.delta_levels = frozenset(techniques[0].delta_levels)

    def domain(self, level: int):
        return self.techniques[0].domain(level)

    def sample_labeled(self, n: int, rng) -> tuple[PathBatch, np.ndarray]:
        """``n`` paths and ``labels[n]``, the index of the technique that drew each path."""
        rng = as_generator(rng)
        counts = rng.multinomial(int(n), self.shares)
        batches = [t.sample(int(c), rng) for t, c in zip(self.techniques, counts)]
        labels = np.repeat(np.arange(len(self.techniques)), counts)
        return concatenate(batches), labels

    def sample(self, n: int, rng) -> PathBatch:
        return self.sample_labeled(n, rng)[0]

    def prefix_pdf(self, batch: PathBatch) -> np.ndarray:
        return np.tensordot(self.shares, prefix_pdfs(self.techniques, batch), axes=1)

    def stop_prob(self, batch: PathBatch) -> np.ndarray:
        pdfs = prefix_pdfs(self.techniques, batch)
        q = self.shares @ path_probabilities(self.techniques, batch, pdfs)
        prefix = self.shares @ _last_prefix(pdfs, batch)
        return np.divide(q, prefix, out=np.ones_like(q), where=prefix > 0)
