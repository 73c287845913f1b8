"""Bidirectional path tracing, Python side: buffers, options and the per-strategy images.

:class:`BDPT` owns what the kernels of :mod:`renderer.kernels.bdpt` write besides the film:
the splat buffers of the fixed pixel blocks (merged into ``film.splat`` after every pass, in
block order, so the image does not depend on the thread count) and, on request, the
image of every strategy ``(s, t)`` with at most ``debug_depth`` segments, weighted and
unweighted. The weighted strategy images of one path length add up to that length's share
of the BDPT image; each unweighted one is an unbiased image of the paths its strategy can
make on its own (zero where it cannot: e.g. t = 1 behind a mirror seen by the camera).

Options: ``heuristic`` ("power", beta = 2, the default; or "balance"), ``light_only``
(t = 1 strategies only, unweighted: plain light tracing), ``debug_depth`` (0: no strategy
images).

Variance: a pass renders one sample per pixel at a time, and each such sub-pass is one
batch: its image (camera-side estimates plus that sub-pass's splats, which land on other
pixels than their samples') is an independent, unbiased image of the pixel, so the spread of
the batches gives each pixel's per-sample variance *including* light tracing
(:meth:`BDPT.variance`; the technique puts it into the film when the render ends). The
film's own accumulators see the camera side only.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from misseries.kernels.weights import BALANCE, POWER
from renderer.film import Film
from renderer.kernels.bdpt import SPLAT_BLOCKS, render_pass, strategy_count
from renderer.kernels.data import KernelScene

HEURISTICS = {"power": (POWER, 2.0), "balance": (BALANCE, 0.0)}
DEFAULT_DEBUG_DEPTH = 5


def strategies(max_depth: int) -> list[tuple[int, int]]:
    """Every strategy ``(s, t)`` with 1 .. ``max_depth`` segments, in debug-image order."""
    return [(s, depth + 1 - s) for depth in range(1, max_depth + 1) for s in range(depth + 1)]


class BDPT:
    """BDPT over a prepared scene; ``render_pass`` adds samples to a :class:`~renderer.film.Film`."""

    def __init__(self, kernel_scene: KernelScene, heuristic: str = "power", light_only: bool = False,
                 debug_depth: int = 0):
        if heuristic not in HEURISTICS:
            raise ValueError(f"bdpt: heuristic must be one of {', '.join(HEURISTICS)}, got {heuristic!r}")
        if isinstance(debug_depth, bool) or int(debug_depth) != debug_depth or debug_depth < 0:
            raise ValueError(f"bdpt: debug_depth must be a non-negative integer, got {debug_depth!r}")
        self.kernel_scene = kernel_scene
        self.heuristic = heuristic
        self.tag, self.param = HEURISTICS[heuristic]
        if light_only not in (True, False):  # also 0 and 1, as the command line's --option gives them
            raise ValueError(f"bdpt: light_only must be true or false (1 or 0), got {light_only!r}")
        self.light_only = bool(light_only)
        self.debug_depth = int(debug_depth)
        cam = kernel_scene.camera
        self.height, self.width = cam.height, cam.width
        n = strategy_count(self.debug_depth) if self.debug_depth else 0
        hw = (self.height, self.width) if n else (1, 1)
        self._block_splats = np.zeros((SPLAT_BLOCKS, self.height, self.width, 3))
        self.debug_weighted = np.zeros((n, *hw, 3))
        self.debug_unweighted = np.zeros((n, *hw, 3))
        self._debug_splat_weighted = np.zeros((SPLAT_BLOCKS, n, *hw, 3))
        self._debug_splat_unweighted = np.zeros((SPLAT_BLOCKS, n, *hw, 3))
        self.debug_splat_weighted = np.zeros((n, *hw, 3))
        self.debug_splat_unweighted = np.zeros((n, *hw, 3))
        self.samples = 0  # pixel samples per pixel rendered by this object (for the debug images)
        self.batch_sum = np.zeros((self.height, self.width, 3))  # sum of the one-sample images, splats included
        self.batch_sum_sq = np.zeros((self.height, self.width, 3))

    def compile(self) -> None:
        """Compile (or load from the cache) the kernels with a pass of zero samples."""
        self.render_pass(Film(self.width, self.height), 0, 0, 0)

    def render_pass(self, film: Film, seed: int, sample_start: int, n_samples: int, sample_terms=None,
                    sample_seed=None) -> int:
        """Add ``n_samples`` samples per pixel (and as many light paths) to ``film``; returns rays traced.

        ``sample_terms`` [H * W, n_samples, D, 3] and ``sample_seed`` [H * W, n_samples, 4], when
        given (zeroed), receive each sample's camera-side estimates by path length and its seed
        sums (:func:`renderer.kernels.bdpt.trace_sample`; used by :mod:`renderer.adapters.bdpt`).
        """
        if (film.height, film.width) != (self.height, self.width):
            raise ValueError(f"bdpt: film is {film.width}x{film.height}, the camera {self.width}x{self.height}")
        n_pixels = self.width * self.height
        if sample_terms is not None and (sample_terms.shape[:2] != (n_pixels, n_samples)
                                         or sample_seed.shape != (n_pixels, n_samples, 4)):
            raise ValueError(f"bdpt: sample_terms must be [{n_pixels}, {n_samples}, D, 3] and sample_seed "
                             f"[{n_pixels}, {n_samples}, 4]")
        if n_samples == 0:  # compiles (or loads) the kernels
            return self._sub_pass(film, seed, int(sample_start), 0, None, None)
        rays = 0
        for k in range(int(n_samples)):
            terms = seeds = None
            if sample_terms is not None:
                terms, seeds = np.zeros((n_pixels, 1) + sample_terms.shape[2:]), np.zeros((n_pixels, 1, 4))
            rays += self._sub_pass(film, seed, int(sample_start) + k, 1, terms, seeds)
            if terms is not None:
                sample_terms[:, k] = terms[:, 0]
                sample_seed[:, k] = seeds[:, 0]
        return rays

    def _sub_pass(self, film: Film, seed: int, sample: int, n_samples: int, sample_terms, sample_seed) -> int:
        """Sample ``sample`` of every pixel (none for ``n_samples = 0``); its image is one batch."""
        n_pixels = self.width * self.height
        bad = np.zeros(n_pixels, dtype=np.int64)
        rays = np.zeros(n_pixels, dtype=np.int64)
        self._block_splats[...] = 0.0
        if self.debug_depth:
            self._debug_splat_weighted[...] = 0.0
            self._debug_splat_unweighted[...] = 0.0
        if sample_terms is None:
            sample_terms, sample_seed = np.zeros((0, 0, 0, 3)), np.zeros((0, 0, 4))
        camera_before = film.total.copy()
        render_pass(self.kernel_scene, np.uint64(seed), sample, n_samples, self.tag, self.param,
                    self.light_only, film.total, film.total_sq, film.count, self._block_splats, bad, rays,
                    self.debug_depth, self.debug_weighted, self.debug_unweighted, self._debug_splat_weighted,
                    self._debug_splat_unweighted, sample_terms, sample_seed)
        splats = self._block_splats.sum(axis=0)
        film.splat += splats
        film.light_paths += n_pixels * n_samples
        film.bad_samples += int(bad.sum())
        if self.debug_depth:
            self.debug_splat_weighted += self._debug_splat_weighted.sum(axis=0)
            self.debug_splat_unweighted += self._debug_splat_unweighted.sum(axis=0)
        if n_samples:
            # one light path per pixel: the splats' film normalisation W * H / light paths is 1
            batch = film.total - camera_before + splats
            self.batch_sum += batch
            self.batch_sum_sq += batch * batch
        self.samples += n_samples
        return int(rays.sum())

    def variance(self) -> np.ndarray:
        """Variance of each pixel's mean over the samples rendered by this object, splats included, [H, W, 3].

        Every sample index is one batch (a sample per pixel and its light paths' splats), so the
        batches are independent and identically distributed: the unbiased sample variance of
        the batch images over their count. Zero below two samples.
        """
        n = self.samples
        if n < 2:
            return np.zeros_like(self.batch_sum)
        mean = self.batch_sum / n
        return np.maximum(self.batch_sum_sq - n * mean * mean, 0.0) / ((n - 1) * n)

    def strategy_images(self) -> dict[tuple[int, int], tuple[np.ndarray, np.ndarray]]:
        """``{(s, t): (weighted, unweighted)}`` images [H, W, 3] of the samples rendered so far."""
        if not self.debug_depth:
            raise ValueError("bdpt: strategy images need debug_depth > 0")
        if self.samples == 0:
            raise ValueError("bdpt: no samples rendered yet")
        camera_scale = 1.0 / self.samples
        splat_scale = 1.0 / self.samples  # W * H / light paths, with W * H light paths per sample
        images = {}
        for index, (s, t) in enumerate(strategies(self.debug_depth)):
            if t == 1:
                images[(s, t)] = (self.debug_splat_weighted[index] * splat_scale,
                                  self.debug_splat_unweighted[index] * splat_scale)
            else:
                images[(s, t)] = (self.debug_weighted[index] * camera_scale,
                                  self.debug_unweighted[index] * camera_scale)
        return images

    def write_strategy_images(self, folder: str | os.PathLike) -> list[Path]:
        """Write ``s<s>_t<t>_weighted.exr`` and ``..._unweighted.exr`` per strategy into ``folder``."""
        from renderer.imageio import write_image

        folder = Path(folder)
        if not folder.is_dir():
            raise ValueError(f"bdpt: debug folder {folder} does not exist")
        written = []
        for (s, t), (weighted, unweighted) in self.strategy_images().items():
            written.append(write_image(folder / f"s{s}_t{t}_weighted.exr", weighted))
            written.append(write_image(folder / f"s{s}_t{t}_unweighted.exr", unweighted))
        return written
