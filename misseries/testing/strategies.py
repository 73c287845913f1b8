"""Hypothesis strategies for random discrete problems: series, techniques and counts.

:func:`discrete_problems` draws a :class:`DiscreteProblem`: a :class:`~misseries.series.TabulatedSeries`
of depth 1 to 4 over finite sets of 1 to 3 points, 1 to 4
:class:`~misseries.techniques.TabulatedTechnique` objects with random conditionals and
continuation probabilities (exactly 0 and exactly 1 included), regions where the integrand
or a density is zero, and positive integer counts. Use it to test your own weightings
against the exact engine::

    @given(discrete_problems())
    def test_mine_is_unbiased(problem):
        assert_unbiased(problem.series, problem.techniques, MyWeighting(), problem.counts)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from hypothesis import strategies as st

from misseries.series import TabulatedSeries
from misseries.techniques import TabulatedTechnique


@dataclass(frozen=True)
class DiscreteProblem:
    """A drawn problem: the series, its techniques and the samples per technique."""

    series: TabulatedSeries
    techniques: list
    counts: np.ndarray

    def __repr__(self) -> str:
        tables = [np.round(t, 3).tolist() for t in self.series.tables]
        techniques = [
            {"s": [np.round(s, 3).tolist() for s in t.continue_prob], "p": [np.round(p, 3).tolist() for p in t.conditional]}
            for t in self.techniques
        ]
        return f"DiscreteProblem(tables={tables}, techniques={techniques}, counts={self.counts.tolist()})"


_probability = st.one_of(st.just(0.0), st.just(1.0), st.floats(0.05, 0.95))
_weight = st.one_of(st.just(0.0), st.floats(0.05, 1.0))
_value = st.one_of(st.just(0.0), st.floats(-2.0, 2.0).filter(lambda v: abs(v) > 1e-3))


def _array(draw, shape, elements) -> np.ndarray:
    size = int(np.prod(shape, dtype=int))
    return np.array(draw(st.lists(elements, min_size=size, max_size=size)), dtype=float).reshape(shape)


def _conditional(draw, shape) -> np.ndarray:
    weights = _array(draw, shape, _weight)
    empty = weights.sum(axis=-1) == 0.0
    if np.any(empty):
        fallback = draw(st.integers(0, shape[-1] - 1))
        weights[empty, fallback] = 1.0
    return weights / weights.sum(axis=-1, keepdims=True)


@st.composite
def tabulated_techniques(draw, sizes, share_tail_with=None):
    """A technique over finite sets of ``sizes``; with ``share_tail_with`` it copies that
    technique's continuation probabilities and conditionals from level 2 on."""
    continue_prob, conditional = [], []
    for k in range(len(sizes)):
        if k and share_tail_with is not None:
            continue_prob.append(share_tail_with.continue_prob[k])
            conditional.append(share_tail_with.conditional[k])
            continue
        shape = tuple(sizes[:k])
        continue_prob.append(_array(draw, shape, _probability) if shape else np.array(draw(_probability)))
        conditional.append(_conditional(draw, tuple(sizes[: k + 1])))
    return TabulatedTechnique(continue_prob, conditional)


@st.composite
def discrete_problems(draw, max_depth: int = 4, max_size: int = 3, max_techniques: int = 4,
                      covered: bool | None = True, shared_tail: bool = False, min_techniques: int = 1):
    """A random :class:`DiscreteProblem`.

    ``covered=True`` zeroes the terms that no technique can reach (so that an unbiased
    weighting exists), ``None`` keeps them as drawn; ``shared_tail=True`` makes every
    technique share the conditionals of the first from level 2 on (the case where the
    seed's path-level heuristic is unbiased).
    """
    depth = draw(st.integers(1, max_depth))
    sizes = [draw(st.integers(1, max_size)) for _ in range(depth)]
    tables = [_array(draw, tuple(sizes[: j + 1]), _value) for j in range(depth)]
    k = draw(st.integers(min_techniques, max_techniques))
    first = draw(tabulated_techniques(sizes))
    techniques = [first] + [draw(tabulated_techniques(sizes, first if shared_tail else None)) for _ in range(k - 1)]
    if covered:
        for j in range(depth):
            reached = np.zeros(tables[j].shape, dtype=bool)
            for t in techniques:
                reached |= _prefix_density(t, j) > 0
            tables[j] = np.where(reached, tables[j], 0.0)
    counts = np.array([draw(st.integers(1, 5)) for _ in range(k)], dtype=float)
    return DiscreteProblem(TabulatedSeries(tables), techniques, counts)


def _prefix_density(technique: TabulatedTechnique, j: int) -> np.ndarray:
    """The table of ``P_{j+1}`` over all prefixes of ``j + 1`` levels."""
    density = np.ones(())
    for k in range(j + 1):
        density = (density * technique.continue_prob[k])[..., None] * technique.conditional[k]
    return density
