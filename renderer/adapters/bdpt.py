"""BDPT as a misseries technique, and what each BDPT pixel sample hands the combined renderer.

**The technique in the seed's parameterization** (THEORY.md section 5). A path seen from the
eye is the sequence of directions ``(omega_1, ..., omega_J)`` leaving its reflection points
towards the light, each in the local shading frame of its point (``z > 0``: the side the
light arrives on, as in :mod:`renderer.adapters.raybundle`). The seed approximates BDPT's
path density by the product of the photon-reflection densities ``w = f |cos|`` from the eye,
``p~_1 = w(omega_eye, omega_1) w(omega_1, omega_2) ...``. For a diffuse reflector of albedo
``a`` that product *is* a random walk: continue with probability ``a``, draw ``omega``
cosine-weighted, so ``P_j = prod_k a cos(theta_k) / pi``. :class:`BDPTDirections` is that
walk under the protocol of :mod:`misseries.technique`, so the core's contract tests, exact
machinery and allocation apply to it.

**Per-sample data.** :class:`BDPTAdapter` renders BDPT (:class:`renderer.bdpt.BDPT`, its MIS
among its own strategies unchanged) and returns, for every pixel sample
(:class:`BDPTSamples`):

* ``terms[p, n, d]`` -- its camera-side estimate split by path length (``d + 1`` segments,
  i.e. ``d`` reflections), RGB;
* ``seed_sums[p, n]`` -- the seed's sums ``S_k = sum L_j^2 / P_kj`` over its connected paths,
  with ``L = c p~_1`` for an estimate ``c`` (RGB mean) of a path with random-walk density
  ``p~_1`` along its own vertices: ``S_1 = sum c^2 p~_1`` (BDPT) and
  ``S_2 = sum c^2 p~_1^2 (2 pi)^j`` (ray bundles, ``P_2j = (2 pi)^-j``);
* ``w_eye[p, n]`` -- ``w(omega_eye, omega_1)`` of its camera walk: the first-level density
  ``P_11`` of the first hit, what prefix weights (docs/theory.md eq. 3.9, m = 1) read;
  ``first_hit[p, n]`` -- the triangle the camera ray hit (-1: none).

Light-tracing strategies (t = 1) land on other pixels than their sample's; the adapter
returns them per pixel and path length (:meth:`BDPTAdapter.splat_terms`). The seed's weights
come from the core (:func:`seed_weights`, through :func:`misseries.heuristics.seed_path_weights`,
eq. 3.7-3.8): no weighting is computed here.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from misseries.domains import Sphere
from misseries.heuristics import seed_path_weights
from misseries.paths import PathBatch
from misseries.rng import as_generator
from renderer.bdpt import BDPT
from renderer.film import Film
from renderer.kernels.data import KernelScene

BDPT_TECHNIQUE, RAY_BUNDLE = 0, 1  # technique indices of the seed's combination
DEFAULT_TERMS = 16


class BDPTDirections:
    """The seed's random-walk model of BDPT on a diffuse reflector of albedo ``a``: ``P_j = prod a cos / pi``."""

    delta_levels = frozenset()

    def __init__(self, albedo: float, depth: int | None = None):
        if not (isinstance(albedo, (int, float)) and 0.0 < albedo <= 1.0):
            raise ValueError(f"BDPTDirections: albedo must lie in (0, 1], got {albedo!r}")
        if depth is not None and (isinstance(depth, bool) or int(depth) != depth or depth < 1):
            raise ValueError(f"BDPTDirections: depth must be a positive integer or None, got {depth!r}")
        if depth is None and albedo >= 1.0:
            raise ValueError("BDPTDirections: an unbounded walk needs albedo < 1 to end")
        self.albedo = float(albedo)
        self.depth = None if depth is None else int(depth)

    def domain(self, level: int) -> Sphere:
        """Every level is a direction on the unit sphere (local frame)."""
        return Sphere()

    def sample(self, n: int, rng) -> PathBatch:
        """``n`` walks: each level survives with probability ``albedo`` and draws a cosine-weighted direction."""
        rng = as_generator(rng)
        n = int(n)
        lengths = np.zeros(n, dtype=np.int64)
        alive = np.ones(n, dtype=bool)
        levels = []
        while alive.any() and (self.depth is None or len(levels) < self.depth):
            alive &= rng.random(n) < self.albedo
            u1, u2 = rng.random(n), rng.random(n)
            r, phi = np.sqrt(u1), 2.0 * math.pi * u2
            direction = np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(np.maximum(0.0, 1.0 - u1))], axis=1)
            levels.append(np.where(alive[:, None], direction, 0.0))
            lengths += alive
        longest = int(lengths.max(initial=0))
        points = np.stack(levels, axis=1)[:, :longest] if longest else np.zeros((n, 0, 3))
        return PathBatch(points, lengths)

    def prefix_pdf(self, batch: PathBatch) -> np.ndarray:
        """``P[n, J]``: ``prod_k albedo cos(theta_k) / pi`` while every direction points above its surface."""
        cos = batch.points[:, :, 2] if batch.depth else np.zeros((batch.n, 0))
        level = np.where((cos > 0.0) & batch.mask, self.albedo * np.maximum(cos, 0.0) / math.pi, 0.0)
        if self.depth is not None:
            level[:, self.depth:] = 0.0
        return np.cumprod(level, axis=1)

    def stop_prob(self, batch: PathBatch) -> np.ndarray:
        """``1 - albedo`` after each level (1 at the depth)."""
        stop = np.full(batch.n, 1.0 - self.albedo)
        if self.depth is not None:
            stop[batch.length >= self.depth] = 1.0
        return stop


class BDPTSamples(NamedTuple):
    """Per-sample data of one pass ([P, n] = pixels x samples; see the module docstring)."""

    terms: np.ndarray  # [P, n, D, 3]
    seed_sums: np.ndarray  # [P, n, 2]: S_1 (BDPT), S_2 (ray bundles)
    w_eye: np.ndarray  # [P, n]
    first_hit: np.ndarray  # [P, n] int: triangle of the first hit, -1 for none


def seed_weights(counts, seed_sums: np.ndarray) -> np.ndarray:
    """The seed's path-level weights ``w[k, S]`` of BDPT (k = 0) and ray bundles (k = 1).

    ``counts = (N_1, N_2)``; ``seed_sums[S, 2]`` the sums ``S_k``. The core's generalized
    balance heuristic with a single term of value 1 and density ``1 / S_k`` (its sum is exactly
    ``S_k``); a sample that carries nothing falls back to the count shares.
    """
    sums = np.asarray(seed_sums, dtype=np.float64).reshape(-1, 2).T
    carries = np.all(sums > 0.0, axis=0) & np.all(np.isfinite(sums), axis=0)
    density = np.where(carries, 1.0 / np.where(carries, sums, 1.0), 1.0)
    terms = carries.astype(np.float64)[:, None]
    length = np.ones(sums.shape[1], dtype=np.int64)
    return seed_path_weights(density[:, :, None], terms, np.asarray(counts, dtype=np.float64), length)


class BDPTAdapter:
    """BDPT feeding the combined renderer: the film, per-sample terms and the splats per path length.

    ``max_terms`` path lengths are kept apart (longer paths count in the film only);
    ``heuristic`` is BDPT's own MIS among its strategies.
    """

    def __init__(self, kernel_scene: KernelScene, max_terms: int = DEFAULT_TERMS, heuristic: str = "power"):
        if isinstance(max_terms, bool) or int(max_terms) != max_terms or max_terms < 1:
            raise ValueError(f"BDPTAdapter: max_terms must be a positive integer, got {max_terms!r}")
        self.max_terms = int(max_terms)
        self.engine = BDPT(kernel_scene, heuristic=heuristic, debug_depth=self.max_terms)
        cam = kernel_scene.camera
        self.film = Film(cam.width, cam.height)
        self.next_sample = 0

    def sample(self, seed: int, n_samples: int = 1) -> BDPTSamples:
        """Render the next ``n_samples`` samples per pixel into :attr:`film`; their per-sample data."""
        n_pixels = self.film.width * self.film.height
        terms = np.zeros((n_pixels, n_samples, self.max_terms, 3))
        seed_data = np.zeros((n_pixels, n_samples, 4))
        self.engine.render_pass(self.film, seed, self.next_sample, n_samples, terms, seed_data)
        self.next_sample += n_samples
        return BDPTSamples(terms, seed_data[:, :, :2], seed_data[:, :, 2], seed_data[:, :, 3].astype(np.int64))

    def splat_terms(self) -> np.ndarray:
        """Light-tracing contributions per path length ``[D, H, W, 3]`` (mean over the samples so far)."""
        images = self.engine.strategy_images()
        return np.stack([images[(d, 1)][0] for d in range(1, self.max_terms + 1)])

    @property
    def image(self) -> np.ndarray:
        """The BDPT image of every sample so far (camera side and splats)."""
        return self.film.mean()
