"""Hand-made discrete problems with independently computed exact variances (allocation tests).

A discrete series here is a set of prefixes ``x_1..x_j`` over ``{0..size-1}``, up to
``depth`` levels, with term values ``L_j`` and, per technique, continuation
probabilities ``s`` and conditionals ``p`` keyed by the prefix. Everything is plain
Python over dictionaries so that the reference numbers share no code with the library.
"""

from __future__ import annotations

import itertools

import numpy as np

from misseries.allocation import PathTable


def random_single_integral(rng, technique_count: int, size: int):
    """Integrand ``l`` and densities ``p[i]`` on ``size`` points; zeros included, covered."""
    integrand = rng.random(size) * (rng.random(size) < 0.8)
    pdf = rng.random((technique_count, size)) * (rng.random((technique_count, size)) < 0.7)
    pdf[0] += 0.05
    pdf /= pdf.sum(axis=1, keepdims=True)
    return integrand, pdf


def single_integral_table(integrand, pdf) -> PathTable:
    """Exact table of a single integral: every point with its probability under each technique."""
    return PathTable.single_integral(integrand, pdf, pdf)


def balance_variance_formula(integrand, pdf, counts) -> float:
    """THEORY.md section 4: ``int l^2 / S - sum_i N_i (int p_i l / S)^2`` with ``S = sum N_k p_k``."""
    total = 0.0
    second = 0.0
    for point in range(len(integrand)):
        mixture = sum(counts[k] * pdf[k][point] for k in range(len(counts)))
        if integrand[point] != 0:
            total += integrand[point] ** 2 / mixture
    for i in range(len(counts)):
        first_moment = sum(
            pdf[i][point] * integrand[point] / sum(counts[k] * pdf[k][point] for k in range(len(counts)))
            for point in range(len(integrand))
            if integrand[point] != 0
        )
        second += counts[i] * first_moment**2
    return total - second


def brute_force_variance(integrand, pdf, weights, counts) -> float:
    """Variance of the multi-sample estimator by enumerating every joint draw of all samples."""
    owners = [i for i in range(len(counts)) for _ in range(counts[i])]
    mean = 0.0
    second = 0.0
    for draw in itertools.product(range(len(integrand)), repeat=len(owners)):
        probability = 1.0
        estimate = 0.0
        for owner, point in zip(owners, draw):
            probability *= pdf[owner][point]
            if pdf[owner][point] > 0:
                estimate += weights[owner][point] * integrand[point] / pdf[owner][point] / counts[owner]
        mean += probability * estimate
        second += probability * estimate**2
    return second - mean**2


class DiscreteSeries:
    """A random discrete series with ``technique_count`` random-walk techniques."""

    def __init__(self, rng, technique_count: int, depth: int, size: int) -> None:
        self.technique_count, self.depth, self.size = technique_count, depth, size
        self.prefixes = [p for j in range(1, depth + 1) for p in itertools.product(range(size), repeat=j)]
        self.term = {p: (rng.random() if rng.random() < 0.8 else 0.0) for p in self.prefixes}
        self.continuation = []
        self.conditional = []
        for i in range(technique_count):
            survive = {}
            choose = {}
            for parent in [()] + [p for p in self.prefixes if len(p) < depth]:
                draw = rng.random()
                survive[parent] = 1.0 if (i == 0 or draw < 0.25) else (0.0 if draw > 0.9 else rng.random())
                weights = rng.random(size) * (rng.random(size) < 0.75)
                if i == 0:
                    weights += 0.1
                if weights.sum() == 0:
                    weights[rng.integers(size)] = 1.0
                for point, value in enumerate(weights / weights.sum()):
                    choose[parent + (point,)] = float(value)
            self.continuation.append(survive)
            self.conditional.append(choose)

    def prefix_pdf(self, i: int, path: tuple) -> float:
        """``P_ij`` of the first ``len(path)`` levels under technique ``i``."""
        density = 1.0
        for k in range(len(path)):
            density *= self.continuation[i][path[:k]] * self.conditional[i][path[: k + 1]]
        return density

    def path_probability(self, i: int, path: tuple) -> float:
        """Probability that technique ``i`` draws exactly ``path`` and then stops."""
        stop = 1.0 if len(path) == self.depth else 1.0 - self.continuation[i][path]
        return self.prefix_pdf(i, path) * stop

    def paths(self):
        """Every path, the empty one first."""
        return [()] + self.prefixes

    def table(self) -> PathTable:
        """Exact enumeration as a :class:`PathTable`."""
        paths = self.paths()
        contributions = np.zeros((len(paths), self.depth))
        pdf = np.ones((self.technique_count, len(paths), self.depth))
        weight = np.zeros((self.technique_count, len(paths)))
        for m, path in enumerate(paths):
            for j in range(1, len(path) + 1):
                contributions[m, j - 1] = self.term[path[:j]]
                for i in range(self.technique_count):
                    pdf[i, m, j - 1] = self.prefix_pdf(i, path[:j])
            for i in range(self.technique_count):
                weight[i, m] = self.path_probability(i, path)
        return PathTable(contributions, pdf, weight)

    def per_term_balance_contribution(self, i: int, path: tuple, counts) -> float:
        """``Y_i(path)`` of the per-term balance combination with ``counts``, from the definitions.

        Zero at levels technique ``i`` cannot reach (its weight there is zero).
        """
        value = 0.0
        for j in range(1, len(path) + 1):
            prefix = path[:j]
            if self.term[prefix] == 0 or self.prefix_pdf(i, prefix) == 0:
                continue
            mixture = sum(counts[k] * self.prefix_pdf(k, prefix) for k in range(self.technique_count))
            weight = counts[i] * self.prefix_pdf(i, prefix) / mixture
            value += weight * self.term[prefix] / self.prefix_pdf(i, prefix)
        return value

    def per_term_balance_moments(self, counts) -> tuple[float, float]:
        """Exact mean and variance of the per-term balance combination with ``counts``."""
        total_mean = 0.0
        total = 0.0
        for i in range(self.technique_count):
            if counts[i] == 0:
                continue
            mean = 0.0
            second = 0.0
            for path in self.paths():
                probability = self.path_probability(i, path)
                if probability == 0:
                    continue
                value = self.per_term_balance_contribution(i, path, counts)
                mean += probability * value
                second += probability * value**2
            total_mean += mean
            total += (second - mean**2) / counts[i]
        return total_mean, total

    def per_term_balance_variance(self, counts) -> float:
        """Exact variance of the per-term balance combination, from the definitions."""
        return self.per_term_balance_moments(counts)[1]

    def pilot_table(self, drawn, pilot_counts) -> PathTable:
        """Table of a pilot that drew the paths ``drawn`` (technique 0's first), as a source builds it."""
        contributions = np.zeros((len(drawn), self.depth))
        pdf = np.ones((self.technique_count, len(drawn), self.depth))
        path_pdf = np.zeros((self.technique_count, len(drawn)))
        for m, path in enumerate(drawn):
            for j in range(1, len(path) + 1):
                contributions[m, j - 1] = self.term[path[:j]]
                for i in range(self.technique_count):
                    pdf[i, m, j - 1] = self.prefix_pdf(i, path[:j])
            for i in range(self.technique_count):
                path_pdf[i, m] = self.path_probability(i, path)
        lengths = np.array([len(path) for path in drawn], dtype=np.int64)
        return PathTable.from_pilot(contributions, pdf, path_pdf, pilot_counts, lengths=lengths)

    def expected_value(self) -> float:
        """The series' exact value ``sum_j sum L_j``."""
        return float(sum(self.term.values()))


class PeakSource:
    """A continuous two-phase source: ``l(x) = 1 + 40 exp(-((x - 0.3) / 0.02)^2)`` on ``[0, 1]``.

    Technique 0 is uniform; technique 1 puts 90 % of its mass uniformly on the peak
    window ``[0.25, 0.35]``. The main run is the per-term balance combination with a
    numpy loop written here, independent of the library's estimator.
    """

    technique_names = ("uniform", "peak window")
    window = (0.25, 0.35)

    def __init__(self):
        from misseries.allocation import PerTermBalance

        self.weighting = PerTermBalance()
        self.runs = 0

    @staticmethod
    def integrand(x):
        return 1.0 + 40.0 * np.exp(-(((x - 0.3) / 0.02) ** 2))

    def pdf(self, x):
        low, high = self.window
        inside = (x >= low) & (x < high)
        window_pdf = np.where(inside, 0.9 / (high - low), 0.1 / (1.0 - (high - low)))
        return np.vstack([np.ones_like(x), window_pdf])

    def sample(self, technique, count, rng):
        if technique == 0:
            return rng.random(count)
        low, high = self.window
        inside = rng.random(count) < 0.9
        outside = rng.random(count) * (1.0 - (high - low))
        outside = np.where(outside < low, outside, outside + (high - low))
        return np.where(inside, low + (high - low) * rng.random(count), outside)

    def pilot(self, pilot_counts, seed):
        rng = np.random.default_rng(seed)
        points = np.concatenate([self.sample(k, c, rng) for k, c in enumerate(pilot_counts)])
        pdf = self.pdf(points)
        return PathTable.from_pilot(self.integrand(points)[:, None], pdf[:, :, None], pdf, pilot_counts)

    def run_samples(self, technique, count):
        counts = np.zeros(2, dtype=np.int64)
        counts[technique] = count
        self.estimates(counts, np.random.default_rng(self.runs), 1)
        self.runs += 1

    def estimates(self, counts, rng, repeats):
        """``repeats`` independent main-run estimates and their variance estimates."""
        total = np.zeros(repeats)
        variance = np.zeros(repeats)
        for technique, count in enumerate(counts):
            if count == 0:
                continue
            points = self.sample(technique, count * repeats, rng).reshape(repeats, count)
            pdf = self.pdf(points.ravel()).reshape(2, repeats, count)
            mixture = np.tensordot(np.asarray(counts, dtype=float), pdf, axes=1)
            values = count * self.integrand(points) / mixture
            total += values.mean(axis=1)
            variance += values.var(axis=1, ddof=1) / count if count > 1 else 0.0
        return total, variance

    def main_run(self, counts, seed):
        import time

        from misseries.allocation import MainRun

        started = time.perf_counter()
        value, variance = self.estimates(counts, np.random.default_rng(seed), 1)
        return MainRun(float(value[0]), float(variance[0]), time.perf_counter() - started)

    def exact_value(self):
        from math import erf, pi, sqrt

        half_width = 0.02 * sqrt(pi) / 2
        return 1.0 + 40.0 * half_width * (erf(0.7 / 0.02) + erf(0.3 / 0.02))
