"""Integral series ``I = sum_j  integral L_j(x_1..x_j)`` (docs/theory.md eq. 1.1).

A series gives, for each level ``j = 1, 2, ...``, the domain of ``x_j`` and evaluates all its
terms along a batch of paths at once. The calling protocol of :class:`Series`:

1. ``series.depth``: the number of levels ``J`` (``None`` when unbounded);
2. ``series.domain(j)``: the domain of level ``j`` (1-based), for ``j <= depth``;
3. ``series.terms(batch)`` -> ``L[n, J_batch]``: ``L[a, j-1] = L_j(x_1..x_j)`` of path ``a``,
   zero where the path has fewer than ``j`` levels; finite everywhere;
4. ``series.exact_value``: the value ``I`` when known (else ``None``), for tests and tables.

Constructors: :class:`TabulatedSeries` (finite sets, every term a table),
:class:`FredholmSeries` (the Neumann series of ``u = f + K u`` read through ``<h, u>``,
eq. 1.2) and :func:`LinearSystemSeries` (the same for ``x = b + A x``, eq. 1.3).
"""

from __future__ import annotations

from typing import Callable, Protocol, runtime_checkable

import numpy as np

from misseries.domains import Domain, FiniteSet
from misseries.paths import PathBatch


@runtime_checkable
class Series(Protocol):
    """An integral series; see the module docstring for the calling protocol."""

    depth: int | None
    exact_value: float | None

    def domain(self, level: int) -> Domain:
        """The domain of level ``level`` (1-based)."""

    def terms(self, batch: PathBatch) -> np.ndarray:
        """``L[n, J]`` along the paths of ``batch``, zero beyond each path's length."""


def check_terms(terms: np.ndarray, batch: PathBatch, owner: str) -> np.ndarray:
    """Validate what a series returned: shape ``[n, J]`` and finite on every existing level."""
    from misseries.kernels.checks import NON_FINITE, check_levels

    terms = np.ascontiguousarray(terms, dtype=float)
    if terms.shape != (batch.n, batch.depth):
        raise ValueError(f"{owner}.terms must return shape {(batch.n, batch.depth)}, got {terms.shape}")
    if check_levels(terms, batch.length, False) == NON_FINITE:
        raise ValueError(f"{owner}.terms returned non-finite values")
    return terms


def _level_of(level: int, depth: int | None, owner: str) -> int:
    if int(level) != level or level < 1 or (depth is not None and level > depth):
        raise ValueError(f"{owner}.domain: level must be an integer in [1, {depth}], got {level}")
    return int(level)


class TabulatedSeries:
    """A series over finite sets whose term ``j`` is the table ``tables[j-1][x_1, ..., x_j]``.

    ``tables[0]`` has shape ``(n_1,)``, ``tables[1]`` shape ``(n_1, n_2)`` and so on: level
    ``j`` is the finite set of ``n_j`` points and the depth is ``len(tables)``.
    """

    def __init__(self, tables):
        tables = [np.asarray(t, dtype=float) for t in tables]
        if not tables:
            raise ValueError("TabulatedSeries: need at least one table")
        for j, table in enumerate(tables):
            if table.ndim != j + 1:
                raise ValueError(f"TabulatedSeries: tables[{j}] must have {j + 1} axes, got shape {table.shape}")
            if j and table.shape[:j] != tables[j - 1].shape:
                raise ValueError(
                    f"TabulatedSeries: tables[{j}] must start with the shape {tables[j - 1].shape} of tables[{j - 1}]"
                )
            if not np.all(np.isfinite(table)):
                raise ValueError(f"TabulatedSeries: tables[{j}] has non-finite entries")
        self.tables = tables
        self.depth = len(tables)
        self.exact_value = float(sum(t.sum() for t in tables))

    def domain(self, level: int) -> FiniteSet:
        return FiniteSet(self.tables[_level_of(level, self.depth, "TabulatedSeries") - 1].shape[-1])

    def terms(self, batch: PathBatch) -> np.ndarray:
        if batch.depth > self.depth:
            raise ValueError(f"TabulatedSeries.terms: paths have {batch.depth} levels, the series {self.depth}")
        index = batch.points[:, :, 0].astype(np.int64)
        out = np.zeros((batch.n, batch.depth))
        for j in range(batch.depth):
            rows = np.flatnonzero(batch.length > j)
            out[rows, j] = self.tables[j][tuple(index[rows, : j + 1].T)]
        return out


class FredholmSeries:
    """The Neumann series of ``u = f + K u`` read through ``<h, u>`` (eq. 1.2).

    ``L_j(x_1..x_j) = h(x_1) K(x_1, x_2) ... K(x_{j-1}, x_j) f(x_j)`` with the same
    ``domain`` at every level. ``source`` (f), ``kernel`` (K) and ``response`` (h) are
    numpy-vectorized: they take points as arrays ``[m]`` (1-D and discrete domains) or
    ``[m, d]`` and return ``[m]`` values. ``depth=None`` keeps every term (unbounded);
    ``exact_value`` is ``<h, u>`` when you know it.
    """

    def __init__(
        self,
        source: Callable,
        kernel: Callable,
        response: Callable,
        domain: Domain,
        depth: int | None = None,
        exact_value: float | None = None,
    ):
        if depth is not None and (int(depth) != depth or depth < 1):
            raise ValueError(f"FredholmSeries: depth must be a positive integer or None, got {depth}")
        if not isinstance(domain, Domain):
            raise ValueError(f"FredholmSeries: domain must be a Domain, got {type(domain).__name__}")
        self.source, self.kernel, self.response = source, kernel, response
        self._domain = domain
        self.depth = None if depth is None else int(depth)
        self.exact_value = None if exact_value is None else float(exact_value)

    def domain(self, level: int) -> Domain:
        _level_of(level, self.depth, "FredholmSeries")
        return self._domain

    def _call(self, name: str, *args) -> np.ndarray:
        values = np.asarray(getattr(self, name)(*args), dtype=float)
        if values.shape != (len(args[0]),):
            raise ValueError(f"FredholmSeries.{name} must return one value per point, got shape {values.shape}")
        if not np.all(np.isfinite(values)):
            raise ValueError(f"FredholmSeries.{name} returned non-finite values")
        return values

    def terms(self, batch: PathBatch) -> np.ndarray:
        """All terms at once: the three functions are called once each on flat point arrays."""
        from misseries.kernels.checks import flatten_levels, neumann_products

        if self.depth is not None and batch.depth > self.depth:
            raise ValueError(f"FredholmSeries.terms: paths have {batch.depth} levels, the series {self.depth}")
        out = np.zeros((batch.n, batch.depth))
        if batch.depth == 0:
            return out
        flat = flatten_levels(batch.points, batch.length)
        if len(flat) == 0:
            return out
        if self._domain.dim == 1:
            flat = flat[:, 0]
        length = batch.length[batch.length > 0]
        starts = np.concatenate(([0], np.cumsum(length)[:-1]))
        later = np.ones(len(flat), dtype=bool)
        later[starts] = False
        steps = np.flatnonzero(later)
        response = self._call("response", flat[starts])
        kernel = self._call("kernel", flat[steps - 1], flat[steps]) if steps.size else np.zeros(0)
        source = self._call("source", flat)
        neumann_products(batch.length, response, kernel, source, out)
        return out


def LinearSystemSeries(matrix, source, response, depth: int | None = None) -> FredholmSeries:
    """The Neumann series of ``x = b + A x`` read through ``<h, x>`` (eq. 1.3).

    A discrete Markov-chain problem: every level is the finite set of the ``n`` unknowns and
    ``L_j = h[x_1] A[x_1, x_2] ... A[x_{j-1}, x_j] b[x_j]``. Unbounded (``depth=None``) needs
    the spectral radius of ``|A|`` below one; ``exact_value`` is then ``h . solve(I - A, b)``,
    for a finite depth the sum of the first ``depth`` terms.
    """
    matrix = np.asarray(matrix, dtype=float)
    source = np.asarray(source, dtype=float)
    response = np.asarray(response, dtype=float)
    if matrix.ndim != 2 or matrix.shape[0] != matrix.shape[1]:
        raise ValueError(f"LinearSystemSeries: matrix must be square, got shape {matrix.shape}")
    n = matrix.shape[0]
    for name, vector in (("source", source), ("response", response)):
        if vector.shape != (n,):
            raise ValueError(f"LinearSystemSeries: {name} must have shape ({n},), got {vector.shape}")
    for name, array in (("matrix", matrix), ("source", source), ("response", response)):
        if not np.all(np.isfinite(array)):
            raise ValueError(f"LinearSystemSeries: {name} has non-finite entries")
    if depth is None:
        radius = float(np.max(np.abs(np.linalg.eigvals(np.abs(matrix)))))
        if radius >= 1.0:
            raise ValueError(
                f"LinearSystemSeries: the spectral radius of |matrix| is {radius:.4g} >= 1, "
                "so the unbounded Neumann series does not converge absolutely; give a finite depth"
            )
        exact = float(response @ np.linalg.solve(np.eye(n) - matrix, source))
    else:
        exact, power = 0.0, source.copy()
        for _ in range(int(depth)):
            exact += float(response @ power)
            power = matrix @ power
    return FredholmSeries(
        source=lambda x: source[x],
        kernel=lambda x, y: matrix[x, y],
        response=lambda x: response[x],
        domain=FiniteSet(n),
        depth=depth,
        exact_value=exact,
    )
