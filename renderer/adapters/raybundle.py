"""Ray-bundle iteration as a misseries technique, and its weights in the combined renderer.

**The technique in the seed's parameterization** (THEORY.md section 5). A light path seen
from the eye is the sequence of directions ``(omega_1, ..., omega_J)``: ``omega_k`` is the
direction from the k-th reflection point towards the next one, written in the local
shading frame of the k-th point (a unit vector; ``z > 0`` is the side the light arrives
on). In iteration n, ray bundles follow the global directions ``+-d_n, +-d_(n-1), ...``;
each is uniform on the sphere and exactly one of its two senses lies in a point's upper
hemisphere, so every level is uniform on that hemisphere: the prefix density is
``P_j = (1 / 2pi)^j`` (zero once a direction points below its surface). Iteration n carries
paths of every length up to its number of bounces and never stops earlier.
:class:`RayBundleDirections` is that technique under the protocol of
:mod:`misseries.technique`, so the core's contract tests and exact machinery apply to it.

**Weights at the eye.** With incoming terms (:mod:`renderer.kernels.raybundle`) each eye
sample knows ``w_eye = f cos`` (the photon-reflection density ``w(omega_eye, omega_1)``) and
the sums ``I_1 = sum_j L_j^2 / (w ... w)`` and ``I_2 = sum_j (2pi)^j L_j^2`` along its
incoming light, which make the seed's un-normalized weights ``v_1 = N_1 / (w_eye I_1)``
(BDPT) and ``v_2 = N_2 / (2pi w_eye^2 I_2)`` (ray bundles). They are the core's
generalized balance heuristic (:func:`misseries.heuristics.seed_path_weights`, docs/theory.md
eq. 3.7-3.8) with ``S_k = sum_j L_j^2 / P_kj`` already summed: :func:`seed_weights` hands the
core a single term of value 1 and density ``1 / S_k``, for which the core's sum is exactly
``S_k``, so the weighting and its guards stay in the core. RGB values are reduced to one
scalar per sample by the mean over the channels. With the first shot (the engine's default)
the direct term ``j = 1`` of both sums comes from the first shot's light samples and the rest
from the iteration, each with the expectation it has in the plain iteration (docs/raybundle.md
eq. 5.6), so the weights are formed the same way.

:class:`RayBundleAdapter` runs the iteration with incoming terms and accumulates, per
pixel, the plain image, the seed-weighted image and the mean weight, with batch-mean
variances for the cost-driven allocation.
"""

from __future__ import annotations

import math

import numpy as np

from misseries.domains import Sphere
from misseries.heuristics import seed_path_weights
from misseries.paths import PathBatch
from misseries.rng import as_generator
from renderer.kernels.data import KernelScene
from renderer.raybundle import BatchMeans, RayBundleIteration

LEVEL_PDF_W = 1.0 / (2.0 * math.pi)  # density of one ray-bundle direction on its hemisphere
BDPT, RAY_BUNDLE = 0, 1  # technique indices of the seed's combination


class RayBundleDirections:
    """Ray bundles as a misseries technique: ``depth`` uniform hemisphere directions, ``P_j = (2pi)^-j``."""

    delta_levels = frozenset()

    def __init__(self, depth: int):
        if isinstance(depth, bool) or int(depth) != depth or depth < 1:
            raise ValueError(f"RayBundleDirections: depth must be a positive integer, got {depth!r}")
        self.depth = int(depth)

    def domain(self, level: int) -> Sphere:
        """Every level is a direction: the unit sphere (local frame, upper half reachable)."""
        return Sphere()

    def sample(self, n: int, rng) -> PathBatch:
        """``n`` paths of ``depth`` directions, each uniform on the upper hemisphere ``z > 0``."""
        rng = as_generator(rng)
        n = int(n)
        z = 1.0 - rng.random((n, self.depth))  # (0, 1]: strictly above the surface
        phi = 2.0 * math.pi * rng.random((n, self.depth))
        r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
        points = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=2)
        return PathBatch(points, np.full(n, self.depth, dtype=np.int64))

    def prefix_pdf(self, batch: PathBatch) -> np.ndarray:
        """``P[n, J]``: ``(1 / 2pi)^j`` while every direction so far points above its surface."""
        level = np.where((batch.points[:, :, 2] > 0.0) & batch.mask, LEVEL_PDF_W, 0.0)
        level[:, self.depth:] = 0.0  # no ray-bundle path is longer than the depth
        return np.cumprod(level, axis=1)

    def stop_prob(self, batch: PathBatch) -> np.ndarray:
        """Ray-bundle paths never stop before the depth: 1 at the depth, 0 before it."""
        return (batch.length == self.depth).astype(np.float64)


def _mean_rgb(values: np.ndarray) -> np.ndarray:
    return np.asarray(values, dtype=np.float64).reshape(-1, 3).mean(axis=1)


def seed_weights(counts, w_eye: np.ndarray, incoming_rw: np.ndarray, incoming_rb: np.ndarray) -> np.ndarray:
    """The seed's path-level weights ``w[k, S]`` of BDPT (k = 0) and ray bundles (k = 1).

    ``counts = (N_1, N_2)``: BDPT samples per pixel and ray-bundle iterations, for all eye
    samples or ``[S, 2]`` for each (a count may be 0: that technique then gets weight 0).
    ``w_eye``, ``incoming_rw`` (``I_1``) and ``incoming_rb`` (``I_2``) are ``[S, 3]`` per eye
    sample. A sample that receives no light carries nothing; it gets the balance weights of
    equal densities, the shares of its counts.
    """
    w = _mean_rgb(w_eye)
    n = np.broadcast_to(np.asarray(counts, dtype=np.float64), (len(w), 2)).T
    if not np.all(np.isfinite(n)) or np.any(n < 0.0) or not n.sum() > 0.0:
        raise ValueError(f"counts: expected finite, non-negative (N_1, N_2), not all zero, got {counts}")
    sums = np.stack([w * _mean_rgb(incoming_rw), 2.0 * math.pi * w * w * _mean_rgb(incoming_rb)])
    carries = np.all(sums > 0.0, axis=0) & np.all(np.isfinite(sums), axis=0)
    # with unit counts and one term of value 1, technique k's weight is its density's share:
    # N_k / S_k where the sample carries (the seed's v_k), N_k where it falls back
    density = np.where(carries, n / np.where(carries, sums, 1.0), n)
    terms = np.ones((len(w), 1))
    length = np.ones(len(w), dtype=np.int64)
    return seed_path_weights(density[:, :, None], terms, np.ones(2), length)


class RayBundleAdapter:
    """Ray-bundle iteration feeding the combined renderer.

    Parameters
    ----------
    kernel_scene
        The prepared scene.
    counts
        ``(N_1, N_2)`` of the seed's weights: BDPT samples per pixel and the ray-bundle
        iterations of the whole render (what the allocation decided, or planned).
    **options
        Passed to :class:`renderer.raybundle.RayBundleIteration` (patches, lines, eye_spp,
        burn_in, seed); incoming terms are always carried, and the emission seen directly is
        the eye samples' own (``emission_spp=0`` unless given), as ``step_terms`` has it.
    """

    def __init__(self, kernel_scene: KernelScene, counts=(1.0, 1.0), batch: int = 16, **options):
        options.setdefault("emission_spp", 0)
        self.engine = RayBundleIteration(kernel_scene, incoming_terms=True, **options)
        self.counts = counts
        shape = (self.engine.height, self.engine.width, 3)
        self.plain = BatchMeans(shape, batch)
        self.weighted = BatchMeans(shape, batch)
        self.total_plain = np.zeros(shape)
        self.total_weighted = np.zeros(shape)
        self.total_weight = np.zeros(shape[:2])
        self.iterations = 0
        self.bad_samples = 0

    @property
    def counts(self) -> np.ndarray:
        """``(N_1, N_2)`` used by the seed weights from now on."""
        return self._counts

    @counts.setter
    def counts(self, value) -> None:
        value = np.asarray(value, dtype=np.float64)
        if value.shape != (2,) or not np.all(np.isfinite(value)) or np.any(value < 0) or not value.sum() > 0:
            raise ValueError(f"counts: expected two non-negative numbers (N_bdpt, N_raybundle), not both 0, got {value}")
        self._counts = value

    def _per_pixel(self, values: np.ndarray) -> np.ndarray:
        eye_spp = self.engine.eye_spp
        h, w = self.engine.height, self.engine.width
        return values.reshape(h, w, eye_spp, -1).mean(axis=2)

    def iterate(self, n: int = 1) -> None:
        """Run ``n`` iterations (after the engine's burn-in) into the accumulators."""
        self.engine.run_burn_in()
        for _ in range(int(n)):
            radiance, w_eye, incoming_rw, incoming_rb = self.engine.step_terms()
            finite = np.all(np.isfinite(radiance), axis=1)
            self.bad_samples += int((~finite).sum())
            radiance = np.where(finite[:, None], radiance, 0.0)
            weight = seed_weights(self.counts, w_eye, incoming_rw, incoming_rb)[RAY_BUNDLE]
            plain = self._per_pixel(radiance)
            weighted = self._per_pixel(radiance * weight[:, None])
            self.plain.add(plain)
            self.weighted.add(weighted)
            self.total_plain += plain
            self.total_weighted += weighted
            self.total_weight += self._per_pixel(weight[:, None])[..., 0]
            self.iterations += 1

    def _mean(self, total: np.ndarray) -> np.ndarray:
        return total / max(self.iterations, 1)

    @property
    def image(self) -> np.ndarray:
        """The unweighted ray-bundle image (running average) [H, W, 3]."""
        return self._mean(self.total_plain)

    @property
    def weighted_image(self) -> np.ndarray:
        """The running average of the seed-weighted eye images [H, W, 3]."""
        return self._mean(self.total_weighted)

    @property
    def weight_image(self) -> np.ndarray:
        """Mean seed weight of ray bundles per pixel [H, W]."""
        return self._mean(self.total_weight)

    def variance(self) -> np.ndarray:
        """Batch-mean variance of :attr:`image` per pixel [H, W, 3] (for the allocation's pilot)."""
        return self.plain.variance_of_mean()

    def weighted_variance(self) -> np.ndarray:
        """Batch-mean variance of :attr:`weighted_image` per pixel [H, W, 3]."""
        return self.weighted.variance_of_mean()
