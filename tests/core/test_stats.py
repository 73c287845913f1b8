import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from misseries.stats import Accumulator, ExactSum

finite = st.floats(allow_nan=False, allow_infinity=False, min_value=-1e150, max_value=1e150)


@settings(max_examples=60)
@given(st.lists(finite, max_size=60))
def test_exact_sum_is_the_correctly_rounded_exact_sum(values):
    total, squares = ExactSum(), ExactSum()
    total.add(values)
    squares.add(values, squares=True)
    assert total.value == math.fsum(values)
    assert squares.value == float(sum((Fraction(v * v) for v in values), Fraction(0)))


def test_exact_sum_handles_subnormals_cancellation_and_range():
    values = [5e-324, -5e-324, 1e308, -1e308, 2.5e-310, 1.0, 1e-16, -0.0, -1e300, 1e300]
    total = ExactSum()
    total.add(values)
    assert total.value == math.fsum(values)
    negative = ExactSum()
    negative.add([-1.5, -1e-300])
    assert negative.value == -1.5


def test_merges_in_any_order_give_the_same_bits():
    rng = np.random.default_rng(8)
    values = rng.standard_normal(5000) * 10.0 ** rng.integers(-20, 20, 5000)
    pieces = np.array_split(values, 13)
    reference = ExactSum()
    reference.add(values)
    for order in (range(13), reversed(range(13)), rng.permutation(13)):
        merged = ExactSum()
        for i in order:
            part = ExactSum()
            part.add(pieces[i])
            merged.merge(part)
        assert merged.value == reference.value
        np.testing.assert_array_equal(merged.chunks, reference.chunks)


def test_accumulator_merge_equals_one_accumulator():
    rng = np.random.default_rng(3)
    batches = [(int(rng.integers(2)), rng.standard_normal(int(rng.integers(1, 50)))) for _ in range(20)]
    single = Accumulator(2)
    for technique, values in batches:
        single.add(technique, values, seconds=0.25)
    left, right = Accumulator(2), Accumulator(2)
    for index, (technique, values) in enumerate(batches):
        (left if index % 3 else right).add(technique, values, seconds=0.25)
    merged = right.merge(left)
    for i in range(2):
        assert merged.mean(i) == single.mean(i)
        assert merged.sample_variance(i) == single.sample_variance(i)
    assert merged.seconds == single.seconds == 5.0
    np.testing.assert_array_equal(merged.samples, single.samples)


def test_sample_variance_is_the_textbook_one():
    values = np.array([1.0, 2.0, 4.0, 8.0])
    accumulator = Accumulator(1)
    accumulator.add(0, values)
    assert accumulator.mean(0) == pytest.approx(values.mean(), rel=1e-15)
    assert accumulator.sample_variance(0) == pytest.approx(values.var(ddof=1), rel=1e-15)


def test_non_finite_values_are_refused():
    with pytest.raises(ValueError, match="non-finite"):
        Accumulator(1).add(0, [1.0, np.nan])
    with pytest.raises(ValueError, match="non-finite"):
        ExactSum().add([np.inf])
    with pytest.raises(ValueError, match="techniques"):
        Accumulator(0)
