"""The combined renderer: BDPT and ray bundles weighted per pixel, samples allocated by cost (docs/combined.md).

The seed's section 7, in four steps:

1. **Pilot** (its own seeds, so the weights do not depend on the main run): the first
   iterations of the ray-bundle chain, with batch means, then ``pilot_spp`` independent BDPT
   images on every ``pilot_stride``-th row and column (two, with a budget, where a plan from
   two gives BDPT almost nothing and no pixel needs a BDPT sample). They give per pixel the per-sample
   variances of BDPT's smooth and direct classes ``var_b`` (together for the plan, apart for
   the weights) and of what its specular class adds ``var_d``, the per-iteration variance
   ``var_r`` of the ray bundles (iterations are correlated: ``var_r = M x`` the batch-mean variance of the mean), and the costs ``c_b``
   (seconds per BDPT pixel sample) and ``c_r`` (seconds per iteration). The chain is built
   once (set-up timed apart) and goes on as the main run's chain.
2. **Allocation**: per *round* (the cost of one BDPT sample per pixel) the real counts
   ``n_p`` and ``M`` that minimise ``sum_p q_p (var_d / n_p + 1 / (n_p a_p + M b_p))`` under the
   round's budget (:func:`misseries.allocation.pixels.solve_pixels`, eq. (C.2)-(C.4)); ``q_p``
   aims at the relative MSE. The optimum scales with the budget, so the weights below do not
   depend on how many rounds the time allows.
3. **Main run**: rounds until the budget is spent; after ``k`` rounds pixel ``p`` has
   ``max(min_spp, round(k n_p))`` BDPT samples and the chain ``round(k M)`` iterations
   (``k`` may be a fraction; ``min_spp`` is 1 where the scene has a mirror, so that every pixel
   has its specular class, else 0).
4. **Weighted sum**, by ``weights``:

   * ``"prefix"`` (default): eq. (C.1), ``I(p) = E_r + D_b + w_2 X_b + (1 - w_2) F_r + w S_b + (1 - w) G_r``
     with ``D_b`` / ``X_b`` / ``S_b`` BDPT's specular / direct (two segments) / smooth classes
     (:mod:`renderer.kernels.combined`), ``E_r`` the ray bundles' emission seen directly (a term
     of its own, theirs alone: :meth:`CombinedRenderer._bundle_emission`), ``F_r`` their first
     shot at the eye (the paths of two segments) and ``G_r`` the rest of their image, and the
     inverse-variance first-hit weights ``w = n_p a_p / (n_p a_p + M b_p)`` and ``w_2`` (BDPT's
     direct class against the first shot) at the counts done; the variances come from the
     pilot and the counts from the plan and the number of rounds, never from the main run's
     sample values, so the sum is unbiased with respect to the ray bundles' patch-discretized
     limit.
   * ``"seed"``: the seed's path-level weights (eq. (C.5)) on every BDPT path and ray-bundle
     eye sample, with ``N_1 = n_p`` and ``N_2 = M``. Biased in general (THEORY.md section 3).

   Half of the pilot's BDPT batches only measure; the other half enters the final image at a
   share fixed by the measuring half (eq. (C.6), :meth:`CombinedRenderer.pilot_share_of`).

:class:`CombinedRenderer` runs it; :func:`render_combined` is the one-call form; the technique
``combined`` of :func:`renderer.render.render` (:mod:`renderer.techniques.combined`) drives it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy import ndimage, stats

from misseries.allocation.pixels import PixelVarianceModel, solve_pixels
from renderer.adapters.raybundle import seed_weights
from renderer.bdpt import HEURISTICS
from renderer.compare import RELMSE_EPSILON
from renderer.kernels import materials
from renderer.kernels.combined import (DIRECT, EMISSION, KINDS, PREFIX_KINDS, SEED, SMOOTH, SPECULAR,
                                       combined_pass)
from renderer.kernels.data import KernelScene
from renderer.kernels.rng import mix64
from renderer.raybundle import DEFAULT_CHAINS, DEFAULT_EYE_SPP, DEFAULT_FIRST_SHOT_EYE, BatchMeans, RayBundleIteration
from renderer.scene.model import BLEND, CONDUCTOR, DIFFUSE

WEIGHTINGS = ("prefix", "seed")
FIRST_SHOT_START = 32  # first-shot pairs per pixel at the eye before the plan, with a budget
FIRST_SHOT_MOST = 512  # ... and the most the plan refines a pixel to
GLOSSY_FIRST = ("bundles", "bdpt")  # who renders the light first reflected by a glossy lobe
OBJECTIVES = ("relative", "absolute")
SPLAT_BLOCKS = 8
_PILOT_STREAM, _MAIN_STREAM, _BUNDLE_STREAM = 0x51, 0xA7, 0x3D
_PILOT_BURN_IN = 2  # iterations before the pilot's batch means: the first ones lack the longer paths
ROUND_STEP = 0.25  # a timed render advances by quarter rounds, so that its last step overshoots little
BIAS_P = 0.001  # false-alarm probability of the ray-bundle bias test per pixel, where there is no bias
BUNDLE_GAP = 4  # iterations dropped between pilot and main run, so the main images forget the pilot's
BDPT_PILOT_STOP = 0.02  # BDPT samples per pixel a round below which the BDPT pilot stops early
PILOT_CAP_BUDGET = 30.0  # seconds of budget the pilot's caps are for; a longer budget raises them in proportion


def _stream(seed: int, stream: int) -> int:
    return int(mix64(np.uint64(seed) ^ np.uint64(stream)) >> np.uint64(1))


def _window_sum(image: np.ndarray, radius: int, mode: str) -> np.ndarray:
    """Sum over the ``(2 radius + 1)^2`` square around each pixel (``mode``: what lies outside, as in scipy.ndimage).

    Summed directly, row pass then column pass: a summed-area table subtracts running totals,
    and next to a firefly (a pilot variance 1e10 times its neighbours') the difference lost
    every digit. The pooled variances of dark pixels then came out negative, and on
    cornell-caustic (seed 1, 30 s) BDPT's weights reached -3.3 and 32.7 (in another run -3e8).
    """
    ones = np.ones(2 * int(radius) + 1)
    rows = ndimage.correlate1d(np.asarray(image, dtype=np.float64), ones, axis=0, mode=mode, cval=0.0)
    return ndimage.correlate1d(rows, ones, axis=1, mode=mode, cval=0.0)


def box_filter(image: np.ndarray, radius: int) -> np.ndarray:
    """Mean over the ``(2 radius + 1)^2`` square around each pixel of a [H, W] image (edges replicated).

    Pilot variances are heavy-tailed per pixel (a pixel whose pilot missed a rare bright
    path reports a tiny variance); pooling them over a neighbourhood steadies them.
    """
    return _window_sum(image, radius, "nearest") / (2 * int(radius) + 1) ** 2


def masked_pool(image: np.ndarray, mask: np.ndarray, radius: int) -> np.ndarray:
    """:func:`box_filter` of the pixels in ``mask`` only, filling the others (radius grows until it reaches some)."""
    weight = mask.astype(np.float64)
    while True:
        covered = box_filter(weight, radius)
        if np.all(covered > 0):
            return box_filter(np.where(mask, image, 0.0), radius) / covered
        radius += 1


def has_glossy(kernel_scene: KernelScene) -> bool:
    """Whether some triangle's material is not Lambertian (its paths may start with a glossy reflection)."""
    kind = kernel_scene.materials[:, materials.KIND]
    return bool(np.any(kind[np.unique(kernel_scene.mesh.material)] != DIFFUSE))


def has_mirror(kernel_scene: KernelScene) -> bool:
    """Whether some triangle's material has an ideal-mirror lobe (a conductor, alone or in a blend).

    Only then can a path have a specular class: without one it is empty by construction.
    """
    table = kernel_scene.materials
    kind, children = table[:, materials.KIND], table[:, materials.CHILDREN:materials.CHILDREN + 2].astype(np.int64)
    used = np.unique(kernel_scene.mesh.material)
    leaves = np.concatenate([used, children[used][kind[used] == BLEND].ravel()])
    return bool(np.any(kind[leaves] == CONDUCTOR))


def precisions(variance: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
    """Per-pixel precision ``1 / var`` with the guards of the combination, in one place.

    An unknown (non-finite) variance gives precision 0: the other technique takes the pixel.
    A zero variance (every pilot sample equal) is floored at ``1e-6`` of the technique's
    median positive variance instead of giving an infinite precision; where the technique
    has none, at ``1e-6`` of ``reference``'s (the other technique's variances: a technique
    exact everywhere, as the first shot is in a furnace, is then far better than the other),
    else at 1.
    """
    variance = np.asarray(variance, dtype=np.float64)
    known = np.isfinite(variance) & (variance >= 0)
    floor = 1.0
    for scale in (variance, reference):
        usable = None if scale is None else np.isfinite(scale) & (scale > 0)
        if usable is not None and usable.any():
            floor = 1e-6 * float(np.median(scale[usable]))
            break
    safe = np.where(known, np.maximum(variance, floor), 1.0)
    return np.where(known, 1.0 / safe, 0.0)


def first_shot_precision(pilot: Pilot, variance: np.ndarray | None = None) -> np.ndarray:
    """The precision of the ray bundles' first shot at the eye (``variance``, default the pilot's), against BDPT's
    direct class: where the first shot is exact everywhere, :func:`precisions` floors it on that class's scale."""
    return precisions(pilot.var_first_shot if variance is None else variance, pilot.var_direct)


def _splat_part(splats: np.ndarray, precision: np.ndarray) -> np.ndarray:
    """The light-tracing part of a per-sample variance, at most the whole ``1 / precision`` (0 where none)."""
    return np.minimum(splats, np.where(precision > 0, 1.0 / np.where(precision > 0, precision, 1.0), 0.0))


def expected_variance_factor(dof: int) -> float:
    """``E[var | s^2] / s^2`` for a variance ``s^2`` measured with ``dof`` degrees of freedom: ``dof / (dof - 2)``.

    The weights and the plan use precisions, and the inverse of a variance measured from a
    few batch means overstates the true precision by this factor on average (``dof / s^2``
    is ``chi-square(dof) / var``, whose inverse has mean ``1 / (dof - 2)``). The variance's
    posterior mean (normal batch means, the scale-invariant prior ``1 / var``) removes that:
    with the pilot's usual 8 batches the ray bundles' variance is 7/5 of the measured one.
    """
    if dof <= 2:
        raise ValueError(f"expected_variance_factor: needs more than 2 degrees of freedom, got {dof}")
    return dof / (dof - 2)


def bdpt_precision(counts: np.ndarray, precision_bdpt: np.ndarray, splat_variance: np.ndarray | float,
                   light_paths: float) -> np.ndarray:
    """Precision of BDPT's smooth class at ``counts`` samples per pixel: ``1 / (v_c / n_p + v_s / n_mean)``.

    ``1 / precision_bdpt`` is the per-sample variance of an image of one sample at every pixel,
    ``splat_variance`` (``v_s``) its light-tracing part and ``v_c`` the rest. A pixel's splats
    come from the light paths of all pixels, ``light_paths`` per pixel on average
    (``n_mean``), so their variance falls with the image's mean count, not the pixel's own:
    where a plan gives a few pixels many samples, ``n_p a`` overstated their precision (on
    cornell-box by a median factor of 5 at the pixels BDPT sampled; docs/combined.md). 0 where
    ``counts`` is 0 or BDPT has no precision.
    """
    counts = np.asarray(counts, dtype=np.float64)
    sampled = (counts > 0) & (precision_bdpt > 0) & (light_paths > 0)
    variance = 1.0 / np.where(sampled, precision_bdpt, 1.0)
    splats = np.minimum(splat_variance, variance)
    total = (variance - splats) / np.where(sampled, counts, 1.0) + splats / max(light_paths, np.finfo(float).tiny)
    return np.where(sampled, 1.0 / total, 0.0)


def prefix_weight(own: np.ndarray, iterations: float, precision_bundles: np.ndarray,
                  fixed_variance: np.ndarray | float = 0.0) -> np.ndarray:
    """BDPT's first-hit weight ``P / (P + B)`` per pixel (1 where neither has precision).

    ``own`` (``P``) is the precision of BDPT's smooth class at its counts (:func:`bdpt_precision`;
    ``n a`` without splats); ``B = M b / (1 + f b M)`` that of ``M`` iterations whose image also
    has a part fixed for the run, of variance ``f`` (``fixed_variance``; ``B = M b`` without one).
    """
    bundles = iterations * precision_bundles / (1.0 + fixed_variance * precision_bundles * iterations)
    total = own + bundles
    return np.where(total > 0, own / np.where(total > 0, total, 1.0), 1.0)


def leave_one_out_pool(image: np.ndarray, radius: int) -> np.ndarray:
    """Mean over the ``(2 radius + 1)^2`` square around each pixel of a [H, W] image, the pixel itself left out.

    A pixel's weight then does not depend on its own values (pixels outside the image do not count).
    """
    image = np.asarray(image, dtype=np.float64)
    count = _window_sum(np.ones_like(image), radius, "constant") - 1.0
    return (_window_sum(image, radius, "constant") - image) / np.maximum(count, 1.0)


def sample_blocks(counts: np.ndarray, n_blocks: int) -> np.ndarray:
    """Bounds ``[n_blocks + 1]`` of blocks of consecutive pixels that hold about equal numbers of samples.

    The BDPT pass gives each thread an equal share of its blocks; blocks of equal pixel counts
    left a thread idle wherever the plan gives one part of the image more samples than another.
    Pixel ``i`` ends the block whose share of the samples it completes.
    """
    cumulative = np.cumsum(counts)
    total = cumulative[-1] if counts.size else 0
    if total == 0:
        return np.linspace(0, counts.size, n_blocks + 1).astype(np.int64)
    targets = total * np.arange(1, n_blocks) / n_blocks
    inner = np.searchsorted(cumulative, targets, side="left") + 1
    return np.concatenate(([0], inner, [counts.size])).astype(np.int64)


class BDPTImages:
    """BDPT samples with per-pixel counts, kept by class (smooth, specular, emission, direct, seed-weighted)."""

    def __init__(self, kernel_scene: KernelScene, heuristic: str = "power", glossy_first_specular: bool = False,
                 mirror_prefix: bool = False, seed_weighted: bool = False, keep_emission: bool = True):
        if heuristic not in HEURISTICS:
            raise ValueError(f"combined: bdpt_heuristic must be one of {', '.join(HEURISTICS)}, got {heuristic!r}")
        self.kernel_scene = kernel_scene
        self.glossy_first_specular = bool(glossy_first_specular)  # light first reflected by a glossy lobe: specular
        self.mirror_prefix = bool(mirror_prefix)  # the mirrors leading a camera walk are seen through
        self.seed_weighted = bool(seed_weighted)  # the seed class and weights (:data:`SEED`) are kept
        self.keep_emission = bool(keep_emission)  # the emission seen directly is rendered (else its class stays 0)
        self.tag, self.param = HEURISTICS[heuristic]
        cam = kernel_scene.camera
        self.height, self.width = cam.height, cam.width
        kinds = KINDS if self.seed_weighted else PREFIX_KINDS  # the seed class, the last, only where kept
        self.camera = np.zeros((kinds, self.height, self.width, 3))
        # each block's splats, summed over the passes; zeroing and adding up 8 images of every
        # class after each pass cost 50 ms a pass at 256 x 256 (a third of a pilot batch's time)
        self._block_splats = np.zeros((SPLAT_BLOCKS, kinds, self.height, self.width, 3))
        self._splats = None  # their sum, kept until the next pass
        self.seed_weight = np.zeros((self.height, self.width, 2))
        self.counts = np.zeros(self.height * self.width, dtype=np.int64)
        self.bad_samples = 0
        self.rays = 0

    def add(self, seed: int, counts: np.ndarray, seed_counts: np.ndarray | None = None,
            bundle_count: float = 1.0) -> None:
        """Add ``counts[p]`` more samples at every pixel (continuing its sample indices)."""
        counts = np.ascontiguousarray(counts, dtype=np.int64).ravel()
        n_bdpt = np.zeros((self.height, self.width)) if seed_counts is None else np.ascontiguousarray(
            seed_counts, dtype=np.float64).reshape(self.height, self.width)
        bad = np.zeros(counts.shape[0], dtype=np.int64)
        rays = np.zeros(counts.shape[0], dtype=np.int64)
        combined_pass(self.kernel_scene, np.uint64(seed), self.counts.copy(), counts,
                      sample_blocks(counts, SPLAT_BLOCKS), self.tag, self.param, n_bdpt, float(bundle_count),
                      self.glossy_first_specular, self.mirror_prefix, self.seed_weighted, self.keep_emission,
                      self.camera, self._block_splats, self.seed_weight, bad, rays)
        self._splats = None
        self.counts += counts
        self.bad_samples += int(bad.sum())
        self.rays += int(rays.sum())

    def clear(self) -> None:
        """Drop every sample (the arrays are kept: their memory is touched already)."""
        for values in (self.camera, self._block_splats, self.seed_weight, self.counts):
            values[...] = 0
        self._splats = None
        self.bad_samples = self.rays = 0

    @property
    def splats(self) -> np.ndarray:
        """Splat sums per class [kinds, H, W, 3]: the blocks' added in a fixed order (thread-count independent)."""
        if self._splats is None:
            self._splats = self._block_splats.sum(axis=0)
        return self._splats

    def image(self, kind: int) -> np.ndarray:
        """Mean of class ``kind``: camera side per own sample count, splats per light path."""
        n = self.counts.reshape(self.height, self.width, 1)
        return np.where(n > 0, self.camera[kind] / np.maximum(n, 1), 0.0) + self.splat_image(kind)

    def splat_image(self, kind: int) -> np.ndarray:
        """The light-tracing part of :meth:`image`: splats to the camera, per light path and pixel area."""
        light_paths = int(self.counts.sum())
        if light_paths == 0:
            return np.zeros((self.height, self.width, 3))
        return self.splats[kind] * (self.width * self.height / light_paths)

    def seed_weight_image(self) -> np.ndarray:
        """Contribution-weighted mean seed weight of BDPT per pixel (camera side)."""
        total = self.seed_weight[..., 1]
        return np.where(total != 0, self.seed_weight[..., 0] / np.where(total != 0, total, 1.0), 0.0)


def one_sample_variance(images: np.ndarray, splats: np.ndarray, light_paths: float) -> np.ndarray:
    """Per-sample variance that images of one sample at *every* pixel would have, from sparser ones.

    ``images`` [B, ...] are independent images with ``light_paths`` samples (and light paths)
    per pixel on average, ``splats`` their light-tracing parts. A pixel's splats come from the
    light paths of all pixels, so in an image that samples a quarter of them they carry four
    times the variance of a full image's, while its camera side is what a full image would
    have: ``var(images) - (1 - light_paths) var(splats)``, clamped at 0. (Taken whole, a pilot
    on every second row and column put BDPT's variance at 2.9 times the truth on
    cornell-glossy; docs/combined.md.)
    """
    variance = images.var(axis=0, ddof=1)
    if light_paths < 1.0:
        variance = variance - (1.0 - light_paths) * splats.var(axis=0, ddof=1)
    return np.maximum(variance, 0.0)


@dataclass
class Pilot:
    """What the pilot measured: per-pixel variances and means, costs, seconds."""

    var_bdpt: np.ndarray  # per-sample variance of BDPT's smooth and direct classes together (the plan's), [H, W]
    var_specular: np.ndarray  # per-sample variance BDPT's specular class adds, var(D + S + X) - var(S + X), [H, W]
    var_bundles: np.ndarray  # per-iteration variance of the ray-bundle image, [H, W]
    var_fixed: np.ndarray  # the seed weights' plan's iteration floor: var_first_shot + var_bias, [H, W]
    var_first_shot: np.ndarray  # variance of the ray bundles' first shot at the eye (fixed for the run), [H, W]
    var_first_shot_light: np.ndarray  # its light-sample part (an upper bound), [H, W]
    var_bias: np.ndarray  # squared bias of the rest of the ray-bundle image (their patch limit), [H, W]
    var_smooth: np.ndarray  # per-sample variance of BDPT's smooth class (three or more segments), [H, W]
    var_direct: np.ndarray  # per-sample variance of BDPT's direct class (two segments), [H, W]
    # pilot mean, [H, W, 3]: BDPT's classes, pooled, and the emission seen directly (the ray bundles' under the prefix weights)
    mean: np.ndarray
    smooth_batches: np.ndarray  # [B, H, W, 3] one-sample images of the smooth class (the measuring batches)
    direct_batches: np.ndarray  # [B, H, W, 3]
    specular_batches: np.ndarray  # [B, H, W, 3]
    smooth_splats: np.ndarray  # [B, H, W, 3] their light-tracing parts (one_sample_variance)
    direct_splats: np.ndarray  # [B, H, W, 3]
    specular_splats: np.ndarray  # [B, H, W, 3]
    light_paths: float  # light paths per pixel of one batch: the share of pixels it samples
    var_splats: np.ndarray  # the light-tracing part of var_bdpt, [H, W] (bdpt_precision)
    var_smooth_splats: np.ndarray  # ... of var_smooth
    var_direct_splats: np.ndarray  # ... of var_direct
    mask: np.ndarray  # [H, W] the pixels the BDPT pilot sampled
    cost_bdpt: float  # seconds per BDPT pixel sample
    cost_iteration: float  # seconds per ray-bundle iteration
    seconds: float  # the pilot's rendering, set-up excluded
    setup_seconds: float  # the ray-bundle chain's set-up (patches, eye samples, first shot)
    reused_image: np.ndarray  # BDPT image (both classes) of the reused batches, unbiased at ``mask``, [H, W, 3]
    reused_samples: int  # batches in ``reused_image`` (0: nothing to reuse)


@dataclass
class BundlePilot:
    """What the chain's pilot measured, before BDPT's pilot (which its variances then meet)."""

    var_bundles: np.ndarray  # per-iteration variance of the chain's image, pooled, before floor and factor, [H, W]
    iterations: int
    batches: int  # batch means of the pilot
    paths: np.ndarray  # the pilot's image less its emission and first shot at the eye, [H, W, 3]
    var_first_shot: np.ndarray  # _fixed_variance, [H, W]
    var_first_shot_light: np.ndarray  # its light-sample part, [H, W]
    cost_iteration: float  # seconds per iteration, measured


@dataclass
class Plan:
    """Per round: real BDPT samples per pixel and ray-bundle iterations, with the weights they imply."""

    bdpt_rate: np.ndarray  # [H, W]
    iterations_rate: float
    predicted_variance: float  # objective per round's budget
    precision_bdpt: np.ndarray  # a_p = 1 / var_b, guarded, [H, W]
    precision_bundles: np.ndarray  # b_p = 1 / var_r, guarded, [H, W]
    first_shot_pairs: np.ndarray | None = None  # [H, W] the first shot's pairs per pixel at the eye after refining
    refine_seconds: float = 0.0


class CombinedRenderer:
    """BDPT + ray bundles on one scene: :meth:`run_pilot`, :meth:`plan`, :meth:`run_rounds`, :meth:`images`.

    Options: ``weights`` ("prefix" or "seed"), ``objective`` ("relative": minimise the
    relative MSE, "absolute": the variance sum), ``pilot_spp`` (BDPT pilot images, 8),
    ``pilot_iterations`` (ray-bundle pilot, 64, batch means of 8), ``min_spp`` (BDPT samples
    every pixel gets; default 1 where the scene has an ideal mirror, whose specular class only
    BDPT renders, else 0), ``bdpt_heuristic`` ("power"),
    ``pool_bdpt`` / ``pool_bundles`` (radius in pixels over which pilot variances are pooled,
    8 and 16. BDPT: its per-sample variances from a few pilot samples are heavy-tailed; at
    radius 3, pixels whose window saw a calm pilot got BDPT weight they did not earn, and 8
    beat 3 on cornell-box, cornell-caustic and room at 30 s. Ray bundles: their errors are
    smooth and their per-pixel estimates heavy-tailed; a short pilot chain's spike left
    regions with a variance the main run never had, and 16 beat 8 at 30 s on cornell-box
    and cornell-glossy; docs/combined.md), ``pool_specular``
    (16: the radius of the specular class's variance, the BDPT part ray bundles cannot render;
    its paths are rare, and at the smooth class's radius most windows of the pilot saw none,
    which starved those pixels of samples: docs/combined.md, *Seventh session*),
    ``cost_bdpt`` / ``cost_iteration`` (seconds per BDPT pixel sample and per iteration: given
    costs replace the measured ones, which makes the allocation, and so the image, reproducible),
    ``budget`` (seconds of the whole render: the pilot then takes about ``pilot_share`` of it,
    0.2, half per technique, within ``2 .. pilot_spp`` BDPT images and ``16 .. pilot_iterations``
    iterations, caps that grow in proportion to a budget beyond 30 s (:meth:`pilot_caps`);
    without it the pilot has ``pilot_spp`` images and ``pilot_iterations`` iterations),
    ``pilot_stride`` (the BDPT pilot samples every 2nd row and column; variances are pooled
    over the sampled pixels), ``bundle_floor`` (0: a ray-bundle iteration's variance is at
    least this times the pixel's squared mean; a guard for chains whose direct light comes
    from rare directions, which a short pilot misses: docs/combined.md, Limits),
    ``reuse_pilot`` (True: half of the pilot's BDPT batches enter the final image at the share
    of :meth:`pilot_share_of`, the other half measures), and the ray-bundle options ``patches``,
    ``lines``, ``eye_spp``, ``eye_per_iteration``, ``burn_in``, ``first_shot_eye`` (first-shot sample pairs per pixel;
    with a budget and the prefix weights the chain starts with ``first_shot_start``, 32, and
    the plan refines pixels by levels of 4 times up to ``first_shot_most``, 512, where it pays:
    :meth:`_refine_first_shot`)
    and ``chains`` (3 as for the ray-bundle technique; the chain is burnt in as one and branches
    into them before the pilot's iterations: see the comment at ``main_chains``), with the
    ray-bundle technique's defaults otherwise;
    ``glossy_first`` ("bdpt" with the prefix weights, "bundles" with the seed's, which weigh
    every path and so need the ray bundles to render them all): who renders the paths of three
    or more segments whose first reflection is by a glossy lobe (docs/combined.md, *Light
    reflected first by a glossy surface*); ``through_mirrors`` (default: with the prefix weights
    where the path length is unbounded): the ray bundles see through the mirrors the eye meets
    first and BDPT's classes count those mirrors out, so that both render what a mirror shows
    (docs/combined.md, *Mirrors seen from the eye*). (One first-shot pair per eye
    sample and 16 eye samples, the earlier defaults, left a fixed direct-light error that no
    weight removes: on cornell-box at 30 s the chain's own image had relMSE 0.0012 against
    0.00048 with 8 eye samples and 128 pairs, docs/combined.md.)
    """

    def __init__(self, kernel_scene: KernelScene, seed: int = 0, weights: str = "prefix",
                 objective: str = "relative", pilot_spp: int = 8, pilot_iterations: int = 64, min_spp: int | None = None,
                 bdpt_heuristic: str = "power", patches: int | None = None, lines: int | None = None, eye_spp: int = DEFAULT_EYE_SPP,
                 burn_in: int = 16, pool_bdpt: int = 8, pool_bundles: int = 16, pool_specular: int = 16,
                 cost_bdpt: float | None = None,
                 cost_iteration: float | None = None, budget: float | None = None, pilot_share: float = 0.2,
                 pilot_stride: int = 2, bundle_floor: float = 0.0, reuse_pilot: bool = True,
                 first_shot_eye: int = DEFAULT_FIRST_SHOT_EYE, eye_per_iteration: int | None = None,
                 chains: int = DEFAULT_CHAINS,
                 glossy_first: str | None = None, first_shot_start: int = FIRST_SHOT_START,
                 first_shot_most: int = FIRST_SHOT_MOST, through_mirrors: bool | None = None):
        if weights not in WEIGHTINGS:
            raise ValueError(f"combined: weights must be one of {', '.join(WEIGHTINGS)}, got {weights!r}")
        if glossy_first is None:  # BDPT takes them wherever the weighting lets it (docs/combined.md)
            glossy_first = "bundles" if weights == "seed" else "bdpt"
        if glossy_first not in GLOSSY_FIRST:
            raise ValueError(f"combined: glossy_first must be one of {', '.join(GLOSSY_FIRST)}, got {glossy_first!r}")
        if glossy_first == "bdpt" and weights == "seed":
            raise ValueError("combined: glossy_first='bdpt' needs the prefix weights (the seed weights weigh every "
                             "path, so the ray bundles must render them all)")
        glossy_to_bdpt = glossy_first == "bdpt"
        if through_mirrors is None:
            through_mirrors = weights == "prefix" and kernel_scene.max_depth < 0
        elif through_mirrors not in (True, False):
            raise ValueError(f"combined: through_mirrors must be True, False or None, got {through_mirrors!r}")
        elif through_mirrors and weights == "seed":
            raise ValueError("combined: through_mirrors needs the prefix weights (the seed weights' densities count "
                             "no mirror seen through)")
        if objective not in OBJECTIVES:
            raise ValueError(f"combined: objective must be one of {', '.join(OBJECTIVES)}, got {objective!r}")
        if min_spp is None:
            min_spp = 1 if has_mirror(kernel_scene) or (glossy_to_bdpt and has_glossy(kernel_scene)) else 0
        for name, value, low in (("pilot_spp", pilot_spp, 2), ("pilot_iterations", pilot_iterations, 16),
                                 ("min_spp", min_spp, 0)):
            if isinstance(value, bool) or int(value) != value or value < low:
                raise ValueError(f"combined: {name} must be an integer >= {low}, got {value!r}")
        self.kernel_scene = kernel_scene
        self.seed = int(seed)
        self.weights, self.objective = weights, objective
        self.pilot_spp, self.pilot_iterations, self.min_spp = int(pilot_spp), int(pilot_iterations), int(min_spp)
        self.bdpt_heuristic = bdpt_heuristic
        for name, value in (("pool_bdpt", pool_bdpt), ("pool_bundles", pool_bundles), ("pool_specular", pool_specular)):
            if isinstance(value, bool) or int(value) != value or value < 0:
                raise ValueError(f"combined: {name} must be an integer >= 0 (a radius in pixels), got {value!r}")
        self.pool_bdpt, self.pool_bundles, self.pool_specular = int(pool_bdpt), int(pool_bundles), int(pool_specular)
        for name, value in (("cost_bdpt", cost_bdpt), ("cost_iteration", cost_iteration)):
            if value is not None and not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"combined: {name} must be a positive number of seconds, got {value!r}")
        self.given_costs = (cost_bdpt, cost_iteration)
        if budget is not None and not (isinstance(budget, (int, float)) and math.isfinite(budget) and budget > 0):
            raise ValueError(f"combined: budget must be a positive number of seconds, got {budget!r}")
        if not (isinstance(pilot_share, (int, float)) and 0 < pilot_share < 1):
            raise ValueError(f"combined: pilot_share must lie in (0, 1), got {pilot_share!r}")
        self.budget, self.pilot_share = budget, float(pilot_share)
        if isinstance(pilot_stride, bool) or int(pilot_stride) != pilot_stride or pilot_stride < 1:
            raise ValueError(f"combined: pilot_stride must be a positive integer, got {pilot_stride!r}")
        if not (isinstance(bundle_floor, (int, float)) and math.isfinite(bundle_floor) and bundle_floor >= 0):
            raise ValueError(f"combined: bundle_floor must be a non-negative number, got {bundle_floor!r}")
        self.pilot_stride, self.bundle_floor = int(pilot_stride), float(bundle_floor)
        if reuse_pilot not in (True, False):  # 1 / 0 accepted, as the command line's --option gives them
            raise ValueError(f"combined: reuse_pilot must be true or false (1 or 0), got {reuse_pilot!r}")
        self.reuse_pilot = bool(reuse_pilot)
        if isinstance(chains, bool) or chains not in (1, 2, 3):
            raise ValueError(f"combined: chains must be 1, 2 or 3, got {chains!r}")
        # The chain is built as one chain, burnt in as one (three from the start, each with a
        # burn-in of its own, had relMSE 0.0020 on cornell-box and 0.0114 on cornell-glossy at
        # 30 s against one chain's 0.0017 and 0.0067, third session), and branches into
        # ``chains`` (:meth:`renderer.raybundle.RayBundleIteration.branch`, no burn-in of their
        # own) before the pilot's batch means, so that they measure the chains the main run goes
        # on with. Three by default (at 30 s, mean relMSE over 8 seeds on cornell-box 0.000411
        # against one chain's 0.000448, over 3 seeds on room 0.00526 against 0.00587,
        # cornell-glossy even: docs/combined-history.md, sixteenth session).
        self.main_chains = int(chains)
        for name, value in (("first_shot_eye", first_shot_eye), ("first_shot_start", first_shot_start),
                            ("first_shot_most", first_shot_most)):
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise ValueError(f"combined: {name} must be a positive integer (sample pairs per pixel), got {value!r}")
        # with a budget and the prefix weights the chain starts with first_shot_start pairs and
        # refines up to first_shot_most where it pays (:meth:`_refine_first_shot`); else it has
        # first_shot_eye from the start
        self.first_shot_eye, self.first_shot_most = int(first_shot_eye), int(first_shot_most)
        staged = budget is not None and weights == "prefix" and first_shot_start < first_shot_most
        self.first_shot_start = int(first_shot_start) if staged else None
        self.bundle_options = dict(patches=patches, lines=lines, eye_spp=eye_spp, burn_in=burn_in,
                                   first_shot_eye=self.first_shot_start or self.first_shot_eye,
                                   eye_per_iteration=eye_per_iteration, chains=1, glossy_first=not glossy_to_bdpt,
                                   through_mirrors=bool(through_mirrors))
        cam = kernel_scene.camera
        self.height, self.width = cam.height, cam.width
        self.pilot: Pilot | None = None
        self.planned: Plan | None = None
        self._plan_model: PixelVarianceModel | None = None  # the allocation's model of the plan (:meth:`_objective`)
        # the prefix weights take the emission seen directly from the ray bundles alone (_bundle_emission)
        self.bdpt = BDPTImages(kernel_scene, bdpt_heuristic, glossy_to_bdpt, bool(through_mirrors),
                               seed_weighted=weights == "seed", keep_emission=weights == "seed")
        self.bundles: RayBundleIteration | None = None
        # the main run's ray-bundle image: with the prefix weights the chain's own running
        # average (restarted after the pilot); the seed weights weigh each eye sample, so they
        # keep the sums of the raw and weighted images and of the weights here
        self.seed_total = np.zeros((self.height, self.width, 3))
        self.seed_weighted = np.zeros((self.height, self.width, 3))
        self.seed_weight = np.zeros((self.height, self.width))
        self.seed_iterations = 0
        self.bundle_bad = 0  # non-finite ray-bundle pixels of the main run, counted as 0
        self.rounds = 0
        self._dither = np.modf(np.arange(1, self.height * self.width + 1) * 0.6180339887498949)[0].reshape(
            self.height, self.width)
        self.main_seconds = 0.0
        self._started = None  # when the pilot began: the budget runs from there

    def compile(self) -> float:
        """Compile (or load) every kernel on empty work, so that the pilot times only rendering."""
        start = time.perf_counter()
        empty = np.zeros(self.height * self.width, dtype=np.int64)
        BDPTImages(self.kernel_scene, self.bdpt_heuristic, self.bdpt.glossy_first_specular,
                   self.bdpt.mirror_prefix, keep_emission=self.bdpt.keep_emission).add(0, empty)
        # one first-shot pair and one emission sample per pixel: the kernels are those of the
        # real chain, but the default 128 pairs and 64 samples made this probe cost 3-4 s a render
        probe = RayBundleIteration(self.kernel_scene, patches=len(self.kernel_scene.mesh.triangles), lines=2,
                                   eye_spp=1, burn_in=0, incoming_terms=self.weights == "seed", first_shot_eye=1,
                                   emission_spp=1, glossy_first=self.bundle_options["glossy_first"],
                                   through_mirrors=self.bundle_options["through_mirrors"])
        probe.step_terms() if self.weights == "seed" else probe.step()
        # the allocation's KKT kernels (a pixel with a specular part takes them)
        solve_pixels(PixelVarianceModel([1.0, 1.0], [1.0, 1.0], None, [1.0, 0.0]), 1.0, 1.0, 10.0)
        return time.perf_counter() - start

    # -- 1. pilot -------------------------------------------------------------------------

    def _pilot_mask(self) -> np.ndarray:
        """The pixels of the BDPT pilot: every ``pilot_stride``-th row and column."""
        mask = np.zeros((self.height, self.width), dtype=bool)
        mask[::self.pilot_stride, ::self.pilot_stride] = True
        return mask

    def pilot_caps(self) -> tuple[int, int]:
        """The most BDPT pilot images and ray-bundle pilot iterations: ``pilot_spp`` and
        ``pilot_iterations``, raised in proportion to a budget beyond :data:`PILOT_CAP_BUDGET`.

        Fixed caps bound the pilot at a few seconds however long the render; at 120 s with caps
        four and five times larger the combined image was better in four paired renders out of
        four (docs/combined.md, *Measured*).
        """
        scale = 1.0 if self.budget is None else max(1.0, self.budget / PILOT_CAP_BUDGET)
        return round(self.pilot_spp * scale), round(self.pilot_iterations * scale)

    def run_pilot(self) -> Pilot:
        """The ray-bundle chain's first iterations, then independent BDPT images; variances and costs.

        The chain is built here once (its set-up timed apart) and goes on as the main run's
        chain: the pilot's iterations are its burn-in, and :data:`BUNDLE_GAP` iterations more of
        each of its chains separate them from the main run's average. With a budget and no
        BDPT sample that every pixel must have (``min_spp`` 0), the BDPT pilot ends after two
        batches where a plan from them gives BDPT almost nothing (:meth:`_bdpt_pays`): the
        time of the batches it would not use goes to the main run.
        """
        seed = _stream(self.seed, _PILOT_STREAM)
        share = None if self.budget is None else 0.5 * self.pilot_share * self.budget  # seconds per technique
        start = self._started = time.perf_counter()
        self.bundles = RayBundleIteration(self.kernel_scene, seed=_stream(self.seed, _BUNDLE_STREAM),
                                          incoming_terms=self.weights == "seed",
                                          **{**self.bundle_options, "burn_in": _PILOT_BURN_IN})
        setup_seconds = time.perf_counter() - start
        start = time.perf_counter()
        chain = self._run_bundle_pilot(share)
        mask = self._pilot_mask()
        batches, bdpt_cost = self._run_bdpt_pilot(seed, share, mask, chain)
        measuring = len(batches) - len(batches) // 2 if self.reuse_pilot and len(batches) >= 3 else len(batches)
        self.pilot = self._measure(batches, measuring, chain, mask, bdpt_cost)
        self.pilot.seconds, self.pilot.setup_seconds = time.perf_counter() - start, setup_seconds
        return self.pilot

    def _run_bundle_pilot(self, share: float | None) -> BundlePilot:
        """The chain's pilot: burn-in, branching, iterations in batch means, then the gap to the main run."""
        chain = self.bundles
        started = time.perf_counter()
        chain.run_burn_in()
        if self.main_chains > 1:  # the pilot measures the chains the main run goes on with
            chain.branch(self.main_chains)
        iterations = self.pilot_caps()[1]
        first = chain.step()  # the pilot's first image, timed to size the pilot
        timed = time.perf_counter()
        if share is not None:
            left = share - (timed - started)
            per_iteration = (timed - started) / chain.steps
            iterations = min(iterations, max(16, int(left / per_iteration) + 1))
        # whole turns of the chains, and batches of whole turns (their stratification is in a batch's mean)
        turns = -(-iterations // chain.chains)
        iterations = turns * chain.chains
        chain.batches = BatchMeans(chain.total.shape, batch=chain.chains * max(1, round(turns / 8)))
        chain.batches.add(first)
        chain.iterate(iterations - 1)
        iteration_seconds = (time.perf_counter() - timed) / (iterations - 1)
        var_first_shot = self._fixed_variance(chain)
        found = BundlePilot(box_filter(chain.variance().mean(axis=2) * iterations, self.pool_bundles), iterations,
                            chain.batches.n_batches, chain.image - self._bundle_emission() - chain.direct_part,
                            var_first_shot,
                            np.minimum(self._pooled_apart(chain.first_shot_light_variance()), var_first_shot),
                            iteration_seconds)
        # every chain burnt in, and BUNDLE_GAP more iterations of each between pilot and main run
        gap = max(BUNDLE_GAP * chain.chains, self.bundle_options["burn_in"] * chain.chains - chain.steps)
        chain.advance(gap)  # no image of these is kept, so none is gathered
        chain.restart_average()  # the main run's image starts here
        return found

    def _run_bdpt_pilot(self, seed: int, share: float | None, mask: np.ndarray,
                        chain: BundlePilot) -> tuple[list[dict[int, np.ndarray]], float]:
        """One-sample BDPT images of the pilot's pixels, per class (camera side and splats), and the cost per sample.

        As many batches as ``share`` seconds allow (``pilot_spp`` at most, at least 2); two
        where :meth:`_bdpt_pays` says that a plan from them gives BDPT almost nothing. Two
        batches all measure, so no image the main run reuses depends on that choice (with
        more, the first two measure too, and the reused ones come after the choice: eq. C.6).
        """
        spp_cap = self.pilot_caps()[0]
        batches = spp_cap
        may_stop = share is not None and self.min_spp == 0
        # one set of images for every batch, cleared in between: the time of the passes after
        # the first is BDPT's cost per sample as the main run pays it (a fresh set's first pass
        # also pays for touching its memory, and a pilot batch's pass is small)
        images = BDPTImages(self.kernel_scene, self.bdpt_heuristic, self.bdpt.glossy_first_specular,
                            self.bdpt.mirror_prefix, keep_emission=self.bdpt.keep_emission)
        found, pass_seconds = [], []
        start = time.perf_counter()
        for batch in range(spp_cap):
            if batch >= batches:
                break
            if batch == 2 and may_stop and not self._bdpt_pays(
                    self._measure(found, 2, chain, mask, float(np.mean(pass_seconds[1:])) / int(mask.sum()))):
                break
            images.clear()
            images.counts[:] = batch  # batch b takes sample index b of the pilot's pixels
            started = time.perf_counter()
            images.add(seed, mask.ravel().astype(np.int64))
            pass_seconds.append(time.perf_counter() - started)
            images.counts[:] = mask.ravel()
            found.append({kind: (images.image(kind), images.splat_image(kind)) for kind in (SMOOTH, DIRECT, SPECULAR)}
                         | ({EMISSION: (images.image(EMISSION), None)} if images.keep_emission else {}))
            if batch == 0 and share is not None:
                batches = min(spp_cap, max(2, int(share / (time.perf_counter() - start))))
        return found, float(np.mean(pass_seconds[1:])) / int(mask.sum())  # seconds per sample; 2 batches or more

    def _bdpt_pays(self, pilot: Pilot) -> bool:
        """Whether the plan from ``pilot`` gives BDPT at least :data:`BDPT_PILOT_STOP` samples per pixel a round."""
        model, round_budget, _, _ = self._plan_model_of(pilot)
        if not model.covered.any():
            return True
        found = solve_pixels(model, pilot.cost_bdpt, pilot.cost_iteration, round_budget, tolerance=1e-3)
        return float(found.sampler_counts.mean()) >= BDPT_PILOT_STOP

    def _measure(self, batches: list[dict[int, tuple[np.ndarray, np.ndarray | None]]], measuring: int,
                 chain: BundlePilot, mask: np.ndarray, bdpt_cost: float) -> Pilot:
        """The pilot's variances from the chain's pilot and the first ``measuring`` BDPT batches; the rest reused."""
        def stacked(kind: int, part: int, chosen: slice) -> np.ndarray:
            return np.array([batch[kind][part] for batch in batches[chosen]])

        measured, reused = slice(0, measuring), slice(measuring, None)
        smooth, direct, specular = (stacked(kind, 0, measured) for kind in (SMOOTH, DIRECT, SPECULAR))
        smooth_splats, direct_splats, specular_splats = (stacked(kind, 1, measured) for kind in (SMOOTH, DIRECT, SPECULAR))
        # the emission seen directly: BDPT's where it renders it (the seed weights), else the ray bundles' alone
        emission = (stacked(EMISSION, 0, measured).mean(axis=0) if self.bdpt.keep_emission
                    else self._bundle_emission())
        # what the main run's BDPT part holds: the emission seen directly only for the seed weights
        reused_batches = [batch[SMOOTH][0] + batch[DIRECT][0] + batch[SPECULAR][0]
                          + (batch[EMISSION][0] if self.bdpt.keep_emission else 0.0) for batch in batches[reused]]
        reused_image = (np.mean(reused_batches, axis=0) if reused_batches
                        else np.zeros((self.height, self.width, 3)))
        light_paths = float(mask.mean())
        # the plan sees the smooth and direct classes as one (step 2); the weights take them apart
        var_bdpt, var_splats, per_sample_smooth = self._class_variance(smooth + direct, smooth_splats + direct_splats,
                                                                       mask, light_paths)
        var_smooth, var_smooth_splats, _ = self._class_variance(smooth, smooth_splats, mask, light_paths)
        var_direct, var_direct_splats, _ = self._class_variance(direct, direct_splats, mask, light_paths)
        per_sample_all = one_sample_variance((smooth + direct + specular).mean(axis=3),
                                             (smooth_splats + direct_splats + specular_splats).mean(axis=3), light_paths)
        var_specular = np.maximum(masked_pool(per_sample_all, mask, self.pool_specular)
                                  - masked_pool(per_sample_smooth, mask, self.pool_specular), 0.0)
        every_class = (smooth + direct + specular).mean(axis=0)
        mean = np.stack([masked_pool(c, mask, self.pool_bdpt) for c in every_class.transpose(2, 0, 1)],
                        axis=2) + emission
        var_bundles = np.maximum(chain.var_bundles, self.bundle_floor * mean.mean(axis=2) ** 2)
        # the ray bundles' longer paths (their image less its emission and first shot) against BDPT's smooth class
        var_bias = self._bundle_bias_squared(chain.paths, smooth, mask, var_bundles / chain.iterations, chain.batches)
        # the plan and the weights take its precision: that of a few batch means is too high on average
        var_bundles = var_bundles * expected_variance_factor(chain.batches - 1)
        cost_bdpt, cost_iteration = self.given_costs
        return Pilot(var_bdpt, var_specular, var_bundles, chain.var_first_shot + var_bias, chain.var_first_shot,
                     chain.var_first_shot_light, var_bias,
                     var_smooth, var_direct, mean, smooth, direct, specular, smooth_splats, direct_splats,
                     specular_splats, light_paths, var_splats, var_smooth_splats, var_direct_splats, mask,
                     cost_bdpt or bdpt_cost, cost_iteration or chain.cost_iteration, 0.0, 0.0, reused_image,
                     len(reused_batches))

    def _class_variance(self, batches: np.ndarray, splats: np.ndarray, mask: np.ndarray,
                        light_paths: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per-sample variance of a BDPT class and its light-tracing part, pooled over ``pool_bdpt``, [H, W] each,
        and the per-sample variance before pooling.

        All are an image's of one sample at every pixel (:func:`one_sample_variance`); the
        splats' part is at most the whole.
        """
        per_sample = one_sample_variance(batches.mean(axis=3), splats.mean(axis=3), light_paths)
        variance = masked_pool(per_sample, mask, self.pool_bdpt)
        splat_part = masked_pool(light_paths * splats.mean(axis=3).var(axis=0, ddof=1), mask, self.pool_bdpt)
        return variance, np.minimum(splat_part, variance), per_sample

    def _fixed_variance(self, chain: RayBundleIteration) -> np.ndarray:
        """Variance of the ray bundles' first shot at the eye, the part of each pixel no iteration changes, [H, W].

        Every iteration's image holds the same first-shot direct light of the pixel's fixed
        eye samples, drawn once (:meth:`renderer.raybundle.RayBundleIteration.fixed_variance`),
        which the batch means cannot see. It is pooled over the ``pool_bdpt`` neighbourhood
        *without* the pixel itself, so that no pixel's weight depends on its own eye samples.
        The emission seen directly is not weighted (:meth:`_bundle_emission`), so its variance
        is left out (the seed weighting weights the eye samples' own, which stays in).
        """
        return self._pooled_apart(chain.fixed_variance(terms=self.weights == "seed", emission=False))

    def _pooled_apart(self, own: np.ndarray) -> np.ndarray:
        """``own`` [H, W] pooled over the ``pool_bdpt`` neighbourhood without each pixel itself (at least radius 1)."""
        return np.maximum(leave_one_out_pool(own, max(1, self.pool_bdpt)), 0.0)  # sums' rounding can dip below 0

    def _bundle_emission(self) -> np.ndarray:
        """The ray bundles' emission seen directly [H, W, 3]: the part of their image the prefix weights leave whole.

        Paths of one segment (the camera sees an emitter) form their own term of the series:
        the chain renders it once, from :data:`renderer.raybundle.DEFAULT_EMISSION_SPP`
        stratified camera samples per pixel, which beats BDPT's few random ones wherever the
        combination gives BDPT fewer samples. The term's weight is 1 for the ray bundles.
        Pooled with the rest, a lamp's edge pixels had handed their large variance to the
        dark pixels beside them, which then went to BDPT (on cornell-box the pooled figure
        was 6 in relMSE units, against an error of 1e-4).
        """
        return self.bundles.emission.reshape(self.height, self.width, 3)

    def _bundle_bias_squared(self, bundles: np.ndarray, bdpt_batches: np.ndarray, mask: np.ndarray,
                             bundles_variance: np.ndarray, bundle_batches: int) -> np.ndarray:
        """Squared bias of the ray bundles' longer paths against BDPT's smooth class, [H, W], pooled over
        ``pool_bundles`` pixels.

        ``bundles`` is the chain's image less its emission and first shot at the eye: the
        paths of three or more segments, which BDPT's smooth class holds too. Ray bundles
        converge to their patch-discretized answer: on glossy surfaces that can be far from
        the true image, and no batch mean sees it. BDPT's pilot image of the smooth class is
        unbiased, so ``(pool(G) - pool(S))^2`` minus the two pooled means' variances estimates
        the squared bias per channel (clamped at 0; mean over the channels); the first shot's
        own error, which the noise terms do not hold, stays out of the comparison. It is an
        error no iteration removes, so it joins the iteration
        floor ``var_f``. A pixel keeps it only where the channel mean of the difference passes
        a two-sided t-test at 0.001 (:data:`BIAS_P`), with Welch-Satterthwaite degrees of
        freedom: the chain's variance comes from a few batch means, and the three channels
        share their error. (A chi-square on the three channels as if independent, the earlier
        gate, let 2.7-3.1% of pure noise through where the channels share it; on cornell-box it
        sent blotches of the ceiling to BDPT.) With a few pilot samples the clamped estimate
        alone is mostly noise: ungated, it raised the combined relMSE on cornell-box from
        0.00073 to 0.0010.
        The pilot's images are independent of the main run's, so weights that read them keep
        the sum unbiased with respect to the ray bundles' own limit.
        """
        radius = self.pool_bundles
        batches = bdpt_batches.shape[0]
        pixels = np.maximum(box_filter(mask.astype(np.float64), radius) * (2 * radius + 1) ** 2, 1.0)
        per_sample = bdpt_batches.var(axis=0, ddof=1)
        difference = np.stack([masked_pool(bundles[..., c], mask, radius)
                               - masked_pool(bdpt_batches[..., c].mean(axis=0), mask, radius) for c in range(3)], axis=2)
        bdpt_noise = np.stack([masked_pool(per_sample[..., c], mask, radius) for c in range(3)], axis=2) / (
            batches * pixels[..., None])
        noise = bdpt_noise + bundles_variance[..., None]
        squared = np.maximum(difference * difference - noise, 0.0).mean(axis=2)
        # the channel mean's variance, at most that of one channel: the channels' errors go together
        mean_noise, bdpt_part = noise.mean(axis=2), bdpt_noise.mean(axis=2)
        tiny = np.finfo(float).tiny
        dof = mean_noise**2 / np.maximum(bdpt_part**2 / np.maximum(pixels * (batches - 1), 1.0)
                                         + bundles_variance**2 / max(bundle_batches - 1, 1), tiny)
        statistic = np.abs(difference.mean(axis=2)) / np.sqrt(np.maximum(mean_noise, tiny))
        return np.where(statistic > stats.t.isf(0.5 * BIAS_P, np.maximum(dof, 1.0)), squared, 0.0)

    # -- 2. allocation --------------------------------------------------------------------

    def plan(self) -> Plan:
        """Real counts per round (the cost of one BDPT sample per pixel) and the prefix weights."""
        if self.pilot is None:
            self.run_pilot()
        pilot = self.pilot
        model, round_budget, importance, (a, b) = self._plan_model_of(pilot)
        self._plan_model = model
        if not model.covered.any():  # nothing to weigh: BDPT alone, at weight 1
            self.planned = Plan(np.ones(a.shape), 0.0, 0.0, a, b)
            return self.planned
        found = solve_pixels(model, pilot.cost_bdpt, pilot.cost_iteration, round_budget, tolerance=1e-4)
        self.planned = Plan(found.sampler_counts.reshape(a.shape), found.iterations, found.variance, a, b)
        if self.first_shot_start is not None:
            started = time.perf_counter()
            self.planned.first_shot_pairs = self._refine_first_shot(round_budget, importance)
            self.planned.refine_seconds = time.perf_counter() - started
        return self.planned

    def _plan_model_of(self, pilot: Pilot) -> tuple[PixelVarianceModel, float, np.ndarray | None,
                                                     tuple[np.ndarray, np.ndarray]]:
        """The allocation's model (C.2) of ``pilot``, the budget of a round, the importance ``q`` and ``(a, b)``.

        With the prefix weights the paths of two segments are their own term, as the weights
        have them: BDPT's direct class against the first shot at the eye, which no iteration
        changes (the model's set-up part), and the iterations weigh the smooth class alone,
        with the squared bias as their floor. The seed weights weigh both together.
        """
        importance = None
        if self.objective == "relative":
            importance = 1.0 / (pilot.mean.mean(axis=2) ** 2 + RELMSE_EPSILON)
        q = None if importance is None else importance.ravel()
        specular = np.where(np.isfinite(pilot.var_specular), pilot.var_specular, 0.0).ravel()
        b = precisions(pilot.var_bundles)
        if self.weights == "prefix":
            a = precisions(pilot.var_smooth)
            floor, splats = pilot.var_bias, pilot.var_smooth_splats
            a2 = precisions(pilot.var_direct)
            first_shot = first_shot_precision(pilot)
            setup = dict(setup_precision_sampler=a2.ravel(), setup_precision=first_shot.ravel(),
                         setup_global_variance=_splat_part(pilot.var_direct_splats, a2).ravel())
        else:
            a = precisions(pilot.var_bdpt)
            floor, splats, setup = pilot.var_fixed, pilot.var_splats, {}
        fixed = np.where(np.isfinite(floor), floor, 0.0).ravel()
        # BDPT's splats fall with the mean count, not the pixel's own (C.1a): the model's global variance
        model = PixelVarianceModel(a.ravel(), b.ravel(), q, specular, fixed, _splat_part(splats, a).ravel(), **setup)
        return model, pilot.cost_bdpt * self.height * self.width, importance, (a, b)

    def _refine_first_shot(self, round_budget: float, importance: np.ndarray | None) -> np.ndarray:
        """Refine the first shot at the eye where that pays; returns the pairs per pixel [H, W].

        The chain started with ``first_shot_start`` pairs per pixel; each level takes the pixels
        refined at the one before (at first, all) to 4 times their pairs, at most
        ``first_shot_most``, where it pays. Going from ``d`` to ``k`` pairs lowers the first
        shot's variance ``var_fs`` by its light-sample part times ``1 - d / k`` (the part
        measured as independent samples would have it, an upper bound); the image's term of two
        segments, BDPT's direct class and the first shot at their inverse-variance weights, then
        falls from ``1 / (P_2 + 1 / var_fs)`` to the same with the lower ``var_fs`` (``P_2``
        BDPT's precision at the plan's final counts). The time the pairs take the main run
        costs it what a second of its rounds lowers the plan's objective at the time left
        (:meth:`_objective`; less than ``V / T`` where the ray bundles' floors, which no time
        lowers, hold much of it). A pixel is refined when the first exceeds the second at the
        seconds per pair the set-up measured. The choice rests on the pilot, the plan and
        ``var_fs``, which is pooled over the *other* pixels, so it does not depend on the pixel's
        own first shot, whose expectation it therefore leaves alone. A refined pixel's ``var_fs`` is the same prediction,
        not measured again: the weights of a pixel would then depend, through its neighbours'
        choices, on its own first shot.
        """
        chain, pilot, plan = self.bundles, self.pilot, self.planned
        left = self.budget - (time.perf_counter() - self._started)
        shape = (self.height, self.width)
        pairs = np.full(shape, self.first_shot_start)
        if left <= 0 or chain.first_shot_seconds <= 0:  # no time left, or no first shot at the eye
            return pairs
        rounds = left / round_budget
        counts = plan.bdpt_rate * rounds
        direct = bdpt_precision(counts, precisions(pilot.var_direct), pilot.var_direct_splats, float(counts.mean()))
        q = np.ones(shape) if importance is None else importance
        seconds_per_pair = chain.first_shot_seconds / (chain.first_shot_pairs.sum() * chain.eye_spp)
        # what a second of the main run is worth: the objective's fall with 1% more rounds
        # (not V / T: the floors do not fall with the time)
        per_second = (self._objective(rounds) - self._objective(1.01 * rounds)) / (0.01 * left)
        candidates = np.ones(shape, dtype=bool)
        done = self.first_shot_start
        while done < self.first_shot_most:  # levels of 4 times the pairs, each where it pays
            more = min(4 * done, self.first_shot_most)
            saved = pilot.var_first_shot_light * (1.0 - done / more)
            before = direct + first_shot_precision(pilot)
            after = direct + first_shot_precision(pilot, pilot.var_first_shot - saved)
            gain = q * (1.0 / np.where(before > 0, before, np.inf) - 1.0 / np.where(after > 0, after, np.inf))
            refined = candidates & (gain > per_second * seconds_per_pair * (more - done))
            if not refined.any():
                break
            chain.refine_first_shot(refined, more)
            pairs[refined] = more
            pilot.var_first_shot = np.where(refined, pilot.var_first_shot - saved, pilot.var_first_shot)
            pilot.var_first_shot_light = np.where(refined, pilot.var_first_shot_light * done / more,
                                                  pilot.var_first_shot_light)
            candidates, done = refined, more
        pilot.var_fixed = pilot.var_first_shot + pilot.var_bias
        return pairs

    def _objective(self, rounds: float) -> float:
        """The plan's objective (C.2) after ``rounds`` rounds of its rates: the allocation's own model's value."""
        plan = self.planned
        return self._plan_model.value(np.append(plan.bdpt_rate.ravel() * rounds, plan.iterations_rate * rounds))

    # -- 3. main run ----------------------------------------------------------------------

    def _target_counts(self, rounds: float) -> tuple[np.ndarray, int]:
        """Counts after ``rounds`` rounds: ``max(min_spp, floor(rounds n_p + u_p))`` and ``max(1, round(rounds M))``.

        ``u_p`` in [0, 1) is a fixed offset per pixel (a golden-ratio sequence over the pixel
        index), so that pixels of similar rates do not all get their next sample in the same
        round (which made a round's cost jump). A pixel the ray bundles have no precision for
        always gets a BDPT sample, and the chain at least one iteration, so that no pixel is
        left without either: a plan of almost no iterations (an iteration that changes
        nothing, as with a bound of two segments, has no variance) once rounded to none, and
        the pixels without BDPT samples lost their smooth part.
        """
        plan = self.planned
        least = np.where(plan.precision_bundles > 0, self.min_spp, max(self.min_spp, 1))
        bdpt = np.maximum(least, np.floor(rounds * plan.bdpt_rate + self._dither)).astype(np.int64)
        return bdpt, max(1, int(math.floor(rounds * plan.iterations_rate + 0.5)))

    def run_rounds(self, n: float = 1) -> None:
        """Run ``n`` more rounds of the main run (pilot and plan first if not done); ``n`` may be a fraction."""
        if not (isinstance(n, (int, float)) and math.isfinite(n) and n > 0):
            raise ValueError(f"combined: rounds must be a positive number, got {n!r}")
        if self.planned is None:
            self.plan()
        start = time.perf_counter()
        seed = _stream(self.seed, _MAIN_STREAM)
        self.rounds += n
        bdpt_target, iterations_target = self._target_counts(self.rounds)
        more = bdpt_target.ravel() - self.bdpt.counts
        if more.any():
            self.bdpt.add(seed, np.maximum(more, 0), self.planned.bdpt_rate, self.planned.iterations_rate)
        if iterations_target > self.bundle_iterations:
            self._iterate_bundles(iterations_target - self.bundle_iterations)
        self.main_seconds += time.perf_counter() - start

    @property
    def bundle_iterations(self) -> int:
        """Ray-bundle iterations in the main run's image."""
        if self.weights == "seed":
            return self.seed_iterations
        return 0 if self.bundles is None else self.bundles.iterations

    def _iterate_bundles(self, n: int) -> None:
        chain = self.bundles
        if self.weights != "seed":  # into the chain's running average, in one pass a frame
            self.bundle_bad += chain.iterate(n)
            return
        for _ in range(n):
            radiance, w_eye, incoming_rw, incoming_rb = chain.step_terms()
            finite = np.isfinite(radiance).all(axis=1)
            self.bundle_bad += int(np.count_nonzero(~finite))
            radiance = np.where(finite[:, None], radiance, 0.0)
            weight = self._bundle_seed_weights(w_eye, incoming_rw, incoming_rb)
            self.seed_total += self._per_pixel(radiance)
            self.seed_weighted += self._per_pixel(radiance * weight[:, None])
            self.seed_weight += self._per_pixel(weight[:, None])[..., 0]
            self.seed_iterations += 1

    def _per_pixel(self, values: np.ndarray) -> np.ndarray:
        spp = self.bundles.eye_spp
        return values.reshape(self.height, self.width, spp, -1).mean(axis=2)

    def _bundle_seed_weights(self, w_eye, incoming_rw, incoming_rb) -> np.ndarray:
        """Seed weight of ray bundles per eye sample with ``N_1 = n_p`` of its pixel (eq. (C.5)).

        ``N_2`` is the planned iterations' rate, as BDPT's side has it (0 gives the ray bundles
        weight 0). A pixel without planned BDPT samples gives the ray bundles the whole weight.
        """
        n_bdpt = np.repeat(self.planned.bdpt_rate.ravel(), self.bundles.eye_spp)
        counts = np.stack([n_bdpt, np.full_like(n_bdpt, self.planned.iterations_rate)], axis=1)
        counts[n_bdpt == 0] = (0.0, 1.0)
        return seed_weights(counts, w_eye, incoming_rw, incoming_rb)[1]

    # -- 4. the weighted sum --------------------------------------------------------------

    def images(self) -> dict[str, np.ndarray]:
        """``bdpt``, ``bdpt_weighted``, ``raybundle``, ``raybundle_weighted``, ``combined``,
        ``weight_bdpt`` and ``weight_raybundle`` ([H, W] shares of each technique in ``combined``).

        ``bdpt`` and ``raybundle`` are the main run's own images (with the prefix weights BDPT
        does not render the emission seen directly, which they take from the ray bundles alone:
        ``bdpt`` shows the ray bundles' there); the weighted ones and ``combined`` hold the
        pilot's BDPT image too, at the share :meth:`pilot_share_of` gives.
        """
        bdpt = sum(self.bdpt.image(kind) for kind in (SMOOTH, DIRECT, SPECULAR))
        bdpt = bdpt + (self.bdpt.image(EMISSION) if self.bdpt.keep_emission else self._bundle_emission())
        iterations = max(self.bundle_iterations, 1)
        bundles = self.seed_total / iterations if self.weights == "seed" else self.bundles.image
        emission = np.zeros_like(bundles)
        weight_direct = None
        if self.weights == "prefix":
            w, weight_direct = self.weights_bdpt()
            emission = self._bundle_emission()
            longer = bundles - emission - self.bundles.direct_part  # light reflected more than once
            bdpt_weighted = (self.bdpt.image(SPECULAR) + w[..., None] * self.bdpt.image(SMOOTH)
                             + weight_direct[..., None] * self.bdpt.image(DIRECT))
            bundles_weighted = ((1.0 - w[..., None]) * longer
                                + (1.0 - weight_direct[..., None]) * self.bundles.direct_image())
            weight_bdpt, weight_bundles = w, 1.0 - w
        else:
            bdpt_weighted = self.bdpt.image(SEED)
            bundles_weighted = self.seed_weighted / iterations
            weight_bdpt = self.bdpt.seed_weight_image()
            weight_bundles = self.seed_weight / iterations if self.bundle_iterations else np.zeros_like(weight_bdpt)
        beta = self.pilot_share_of()
        bdpt_weighted = beta[..., None] * self.pilot.reused_image + (1.0 - beta[..., None]) * bdpt_weighted
        bundles_weighted = (1.0 - beta[..., None]) * bundles_weighted + emission
        weight_bdpt, weight_bundles = beta + (1.0 - beta) * weight_bdpt, (1.0 - beta) * weight_bundles
        combined = bdpt_weighted + bundles_weighted
        images = dict(bdpt=bdpt, bdpt_weighted=bdpt_weighted, raybundle=bundles, raybundle_weighted=bundles_weighted,
                      combined=combined, weight_bdpt=weight_bdpt, weight_raybundle=weight_bundles)
        if weight_direct is not None:
            images["weight_bdpt_direct"] = beta + (1.0 - beta) * weight_direct
        return images

    def pilot_share_of(self) -> np.ndarray:
        """The weight ``beta_p`` of the pilot's reused BDPT image ``P`` in the final image, [H, W] (eq. (C.6)).

        The pilot's BDPT batches are split: the first half (rounded up) *measures* (every
        variance, the plan, the weights), the rest is *reused*. The final image is
        ``beta P + (1 - beta) I_main`` with the inverse-variance share
        ``beta = V_main / (V_main + V_P)`` of the predicted variances, which come from the
        measuring batches and the counts alone. ``P`` (BDPT's unbiased image at the pilot's
        pixels) is independent of all of that, and the main run's image is unbiased for any
        weights and counts the pilot chose, so the sum is unbiased. 0 off the pilot's pixels.
        """
        pilot = self.pilot
        if pilot is None or pilot.reused_samples == 0 or self.rounds == 0:
            return np.zeros((self.height, self.width))
        main = self._main_variance().mean(axis=2)
        reused = self._pooled_bdpt(1.0, 1.0, "pilot").mean(axis=2) / pilot.reused_samples
        total = main + reused
        share = np.where(total > 0, main / np.where(total > 0, total, 1.0), 0.0)
        return np.where(pilot.mask & np.isfinite(share), share, 0.0)

    def weights_bdpt(self) -> tuple[np.ndarray, np.ndarray]:
        """BDPT's prefix weights per pixel at the counts done so far, [H, W]: of its smooth and of its direct class.

        The smooth class (three or more segments) is weighed against the ray bundles' longer
        paths, of precision ``M b / (1 + var_bias b M)``; the direct class (two segments)
        against their first shot at the eye, of precision ``1 / var_first_shot`` however many
        iterations run. The counts follow from the plan and the number of rounds, never from
        the values of the main run's samples, so weights of the counts done keep the sum
        unbiased.
        """
        pilot = self.pilot
        counts = self.bdpt.counts.reshape(self.height, self.width).astype(np.float64)
        bdpt_rate = np.where(self.planned.bdpt_rate > 0, counts, 0.0)
        mean_count = float(counts.mean())
        smooth = bdpt_precision(bdpt_rate, precisions(pilot.var_smooth), pilot.var_smooth_splats, mean_count)
        direct = bdpt_precision(bdpt_rate, precisions(pilot.var_direct), pilot.var_direct_splats, mean_count)
        return (prefix_weight(smooth, float(self.bundle_iterations), self.planned.precision_bundles, pilot.var_bias),
                prefix_weight(direct, 1.0, first_shot_precision(pilot)))

    def _pooled_bdpt(self, w, w_direct, part: str) -> np.ndarray:
        """Per-sample variance of the pilot's ``D + w S + w_direct X`` [H, W, 3], pooled over the pilot's pixels.

        ``part``: "pilot", as the pilot's own images have it (the reused ones); "full", as
        images of a sample at every pixel would have it (:func:`one_sample_variance`), and
        "splats", the light-tracing part of that.
        """
        pilot = self.pilot
        images = pilot.specular_batches + w * pilot.smooth_batches + w_direct * pilot.direct_batches
        splats = pilot.specular_splats + w * pilot.smooth_splats + w_direct * pilot.direct_splats
        if part == "full":
            per_sample = one_sample_variance(images, splats, pilot.light_paths)
        elif part == "splats":
            per_sample = pilot.light_paths * splats.var(axis=0, ddof=1)
        else:
            per_sample = images.var(axis=0, ddof=1)
        return np.stack([masked_pool(c, self.pilot.mask, self.pool_bdpt) for c in per_sample.transpose(2, 0, 1)], axis=2)

    def _main_variance(self) -> np.ndarray:
        """The main run's predicted variance [H, W, 3]: ``var(D + w S + w_2 X) / n_p``
        ``+ (1 - w)^2 (var_bias + var_r / M) + (1 - w_2)^2 var_first_shot``."""
        pilot = self.pilot
        if self.weights == "prefix":
            w, w_direct = (weight[..., None] for weight in self.weights_bdpt())
        else:  # every path weighted by the seed's heuristic: BDPT's per-sample variance as it is
            w = w_direct = np.ones((self.height, self.width, 1))
        n = self.bdpt.counts.reshape(self.height, self.width, 1)
        full, splats = self._pooled_bdpt(w, w_direct, "full"), self._pooled_bdpt(w, w_direct, "splats")
        splats = np.minimum(splats, full)
        mean_count = float(n.mean())
        variance = (full - splats) / np.maximum(n, 1) + (splats / mean_count if mean_count > 0 else 0.0)
        if self.bundle_iterations:
            bundles = pilot.var_bias + pilot.var_bundles / self.bundle_iterations
            variance = variance + (1.0 - w) ** 2 * bundles[..., None]
        return variance + (1.0 - w_direct) ** 2 * pilot.var_first_shot[..., None]

    def predicted_variance(self) -> np.ndarray:
        """Variance of each pixel of the combined image from the pilot, [H, W, 3].

        ``(1 - beta)^2 V_main + beta^2 V_P``: the main run's (:meth:`_main_variance`; per-sample
        variances from the measuring pilot batches; the classes share their samples; for the
        seed weights ``w = 1``) and the reused pilot image's, with ``beta`` of
        :meth:`pilot_share_of`.
        """
        variance = self._main_variance()
        beta = self.pilot_share_of()[..., None]
        if np.any(beta > 0):
            pilot = self.pilot
            reused = self._pooled_bdpt(1.0, 1.0, "pilot") / pilot.reused_samples
            variance = (1.0 - beta) ** 2 * variance + beta**2 * reused
        if self.weights == "prefix":  # the emission seen directly, the ray bundles' alone
            variance = variance + self.bundles.emission_variance.reshape(self.height, self.width, 3)
        return variance

    @property
    def bad_samples(self) -> int:
        """Non-finite samples counted as 0: BDPT estimates and ray-bundle pixels of the main run."""
        return self.bdpt.bad_samples + self.bundle_bad


@dataclass
class CombinedResult:
    """A finished combined render: the images of :meth:`CombinedRenderer.images` and its figures."""

    images: dict
    variance: np.ndarray
    pilot: Pilot
    plan: Plan
    rounds: float
    bdpt_spp_mean: float
    iterations: int
    seconds: float
    main_seconds: float
    compile_seconds: float
    weights: str
    setup_seconds: float  # the ray-bundle chain's set-up, inside ``seconds``
    plan_seconds: float  # the allocation, inside ``seconds``

    @property
    def image(self) -> np.ndarray:
        return self.images["combined"]


def render_combined(kernel_scene: KernelScene, seconds: float | None = None, rounds: int | None = None,
                    seed: int = 0, **options) -> CombinedResult:
    """Pilot, allocation and main run within ``seconds`` (pilot included) or for ``rounds`` rounds."""
    if (seconds is None) == (rounds is None):
        raise ValueError("render_combined: give exactly one of seconds and rounds")
    if seconds is not None and not seconds > 0:
        raise ValueError(f"render_combined: seconds must be positive, got {seconds!r}")
    if rounds is not None and (int(rounds) != rounds or rounds < 1):
        raise ValueError(f"render_combined: rounds must be a positive integer, got {rounds!r}")
    if seconds is not None:
        options.setdefault("budget", seconds)
    engine = CombinedRenderer(kernel_scene, seed=seed, **options)
    compile_seconds = engine.compile()
    start = time.perf_counter()
    engine.run_pilot()
    planned = time.perf_counter()
    engine.plan()
    plan_seconds = time.perf_counter() - planned
    if rounds is not None:
        engine.run_rounds(int(rounds))
    else:
        step = ROUND_STEP
        engine.run_rounds(step)
        while True:
            left = seconds - (time.perf_counter() - start)
            per_round = engine.main_seconds / engine.rounds
            if left < step * per_round:
                break
            engine.run_rounds(max(step, step * math.floor(0.5 * left / per_round / step)))
    return CombinedResult(engine.images(), engine.predicted_variance(), engine.pilot, engine.planned, engine.rounds,
                          float(engine.bdpt.counts.mean()), engine.bundle_iterations, time.perf_counter() - start,
                          engine.main_seconds, compile_seconds, engine.weights, engine.pilot.setup_seconds,
                          plan_seconds)
