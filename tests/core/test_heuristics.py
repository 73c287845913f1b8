import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from misseries import Balance, Cutoff, Maximum, Power
from misseries.heuristics import check_pdfs, prefix_weights, seed_path_weights
from misseries.kernels.weights import heuristic_weight

HEURISTICS = [Balance(), Power(2.0), Power(0.5), Maximum(), Cutoff(0.3), Cutoff(0.0), Cutoff(1.0)]

densities = st.one_of(st.just(0.0), st.floats(1e-6, 1e6))


@st.composite
def pdf_arrays(draw):
    k = draw(st.integers(1, 4))
    shape = (k, draw(st.integers(1, 6)), draw(st.integers(1, 4)))
    pdfs = draw(hnp.arrays(float, shape, elements=densities))
    counts = draw(hnp.arrays(float, (k,), elements=st.integers(1, 9).map(float)))
    return pdfs, counts


@settings(max_examples=60)
@given(pdf_arrays())
def test_weights_sum_to_one_where_some_density_is_positive(case):
    pdfs, counts = case
    covered = np.any(pdfs > 0, axis=0)
    for heuristic in HEURISTICS:
        w = heuristic(pdfs, counts)
        assert np.all(w >= 0) and np.all(np.isfinite(w))
        np.testing.assert_allclose(w.sum(axis=0)[covered], 1.0, rtol=1e-12, err_msg=repr(heuristic))
        assert np.all(w.sum(axis=0)[~covered] == 0)
        assert np.all(w[pdfs == 0] == 0), "a technique that cannot draw the term gets no weight"


@settings(max_examples=30)
@given(pdf_arrays())
def test_array_forms_are_the_scalar_forms(case):
    pdfs, counts = case
    for heuristic in HEURISTICS:
        w = heuristic(pdfs, counts)
        a, j = pdfs.shape[1] - 1, pdfs.shape[2] - 1
        for i in range(pdfs.shape[0]):
            assert w[i, a, j] == heuristic_weight(heuristic.tag, heuristic.param, pdfs[:, a, j].copy(), counts, i)


def test_closed_forms():
    pdfs = np.array([[[1.0]], [[3.0]], [[0.5]]])
    counts = np.array([2.0, 1.0, 2.0])
    weighted = np.array([2.0, 3.0, 1.0])
    np.testing.assert_allclose(Balance()(pdfs, counts)[:, 0, 0], weighted / 6.0)
    np.testing.assert_allclose(Power(2)(pdfs, counts)[:, 0, 0], weighted**2 / 14.0)
    np.testing.assert_allclose(Power(1)(pdfs, counts), Balance()(pdfs, counts), rtol=1e-15)
    np.testing.assert_array_equal(Maximum()(pdfs, counts)[:, 0, 0], [0, 1, 0])
    np.testing.assert_allclose(Cutoff(0.5)(pdfs, counts)[:, 0, 0], [0.4, 0.6, 0.0])
    ties = Maximum()(np.array([[[1.0]], [[1.0]]]), np.ones(2))
    np.testing.assert_array_equal(ties[:, 0, 0], [0.5, 0.5])


def test_power_survives_huge_and_tiny_densities():
    pdfs = np.array([[[1e300]], [[1e-300]]])
    w = Power(3)(pdfs, np.ones(2))
    assert w[0, 0, 0] == 1.0 and w[1, 0, 0] == 0.0


def test_pair_form_is_the_power_weight_of_two_strategies():
    from misseries.kernels.weights import power_pair_weight, power_weight

    rng = np.random.default_rng(7)
    pairs = np.concatenate([rng.exponential(1.0, (200, 2)), [[0.0, 1.0], [1.0, 0.0], [0.0, 0.0], [1.0, np.inf], [1e300, 1e-300]]])
    ones = np.ones(2)
    for beta in (2.0, 0.5, 3.0):
        for a, b in pairs:
            pair = power_pair_weight(a, b, beta)
            general = power_weight(np.array([a, b]), ones, 0, beta)
            assert pair == pytest.approx(general, rel=1e-14, abs=1e-300), (a, b, beta)


def test_seed_weights_are_the_seed_formula():
    terms = np.array([[1.0, 2.0, 0.0]])
    pdfs = np.array([[[0.5, 0.25, 0.0]], [[0.2, 0.5, 0.0]]])
    counts = np.array([1.0, 3.0])
    v = counts / np.array([1 / 0.5 + 4 / 0.25, 1 / 0.2 + 4 / 0.5])
    w = seed_path_weights(pdfs, terms, counts, np.array([2]))
    np.testing.assert_allclose(w[:, 0], v / v.sum(), rtol=1e-14)
    zero = seed_path_weights(pdfs, np.zeros((1, 3)), counts, np.array([2]))
    np.testing.assert_allclose(zero[:, 0], [0.25 / 1.75, 1.5 / 1.75])


def test_prefix_weights_use_the_first_levels():
    rng = np.random.default_rng(4)
    pdfs = rng.random((3, 5, 4))
    counts = np.array([1.0, 2.0, 3.0])
    w = prefix_weights(pdfs, counts, 2)
    per_term = Balance()(pdfs, counts)
    np.testing.assert_array_equal(w[:, :, :2], per_term[:, :, :2])
    for j in (2, 3):
        np.testing.assert_array_equal(w[:, :, j], per_term[:, :, 1])


@pytest.mark.parametrize(
    "pdfs, counts, message",
    [
        (np.full((2, 1, 1), -1.0), np.ones(2), "non-negative"),
        (np.full((2, 1, 1), np.nan), np.ones(2), "finite"),
        (np.ones((2, 1, 1)), np.zeros(2), "counts"),
        (np.ones((2, 1, 1)), np.array([1.0, -1.0]), "counts"),
        (np.ones((2, 1, 1)), np.ones(3), "one per technique"),
        (np.ones((2, 1)), np.ones(2), "shape"),
    ],
)
def test_bad_input(pdfs, counts, message):
    with pytest.raises(ValueError, match=message):
        check_pdfs(pdfs, counts)
    with pytest.raises(ValueError, match=message):
        Balance()(pdfs, counts)


def test_bad_parameters():
    with pytest.raises(ValueError, match="beta"):
        Power(0.0)
    with pytest.raises(ValueError, match="alpha"):
        Cutoff(1.5)
    with pytest.raises(ValueError, match="order"):
        prefix_weights(np.ones((1, 1, 1)), np.ones(1), 0)


@settings(max_examples=40)
@given(pdf_arrays(), st.data())
def test_seed_weights_sum_to_one_on_every_path(case, data):
    pdfs, counts = case
    n, depth = pdfs.shape[1:]
    length = np.array(data.draw(st.lists(st.integers(1, depth), min_size=n, max_size=n)))
    terms = np.array(data.draw(st.lists(st.floats(-3, 3), min_size=n * depth, max_size=n * depth))).reshape(n, depth)
    alive = np.arange(depth) < length[:, None]
    pdfs = np.where(alive, np.maximum(pdfs, 1e-3), 0.0)  # drawn paths have positive densities
    terms = np.where(alive, terms, 0.0)
    w = seed_path_weights(pdfs, terms, counts, length)
    assert np.all(w >= 0)
    np.testing.assert_allclose(w.sum(axis=0), 1.0, rtol=1e-12)


def test_heuristic_tags_match_the_kernels():
    from misseries.kernels import weights as kernels

    assert (Balance.tag, Power.tag, Maximum.tag, Cutoff.tag) == (kernels.BALANCE, kernels.POWER, kernels.MAXIMUM, kernels.CUTOFF)
