"""Bidirectional path tracing as a technique of the render loop (engine: renderer.bdpt.BDPT).

The render's variance image covers every strategy, light tracing's splats included (per-sample
batches, :meth:`renderer.bdpt.BDPT.variance`).

Options: ``heuristic`` ("power" or "balance"), ``light_only`` (plain light tracing, t = 1),
``debug_depth`` and ``debug_strategies`` (a folder: the per-strategy images, weighted and
unweighted, are written there as EXR when the render ends; ``debug_depth`` defaults to
:data:`renderer.bdpt.DEFAULT_DEBUG_DEPTH` then).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from renderer.bdpt import BDPT, DEFAULT_DEBUG_DEPTH
from renderer.film import Film
from renderer.kernels.data import KernelScene
from renderer.render import register_technique
from renderer.scene.model import Scene

_OPTIONS = ("heuristic", "light_only", "debug_depth", "debug_strategies")


@register_technique("bdpt")
class BDPTTechnique:
    """All (s, t) strategies of BDPT combined by Veach's MIS (power heuristic by default)."""

    def __init__(self, scene: Scene | None, kernel_scene: KernelScene, **options):
        unknown = sorted(set(options) - set(_OPTIONS))
        if unknown:
            raise ValueError(f"technique 'bdpt': unknown options {unknown}; known: {', '.join(_OPTIONS)}")
        folder = options.pop("debug_strategies", None)
        self.debug_folder = Path(folder) if folder is not None else None
        if self.debug_folder is not None and not self.debug_folder.is_dir():
            raise ValueError(f"technique 'bdpt': debug_strategies folder {self.debug_folder} does not exist")
        if self.debug_folder is not None and options.get("debug_depth") is None:
            options["debug_depth"] = DEFAULT_DEBUG_DEPTH
        options = {k: v for k, v in options.items() if v is not None}
        self.engine = BDPT(kernel_scene, **options)

    def compile(self) -> None:
        """Compile (or load) the kernels with a pass of zero samples."""
        self.engine.compile()

    def render_pass(self, film: Film, seed: int, sample_start: int, n_samples: int) -> int:
        """Add ``n_samples`` samples per pixel to ``film``; returns the number of rays traced."""
        return self.engine.render_pass(film, seed, sample_start, n_samples)

    def finish(self, film: Film) -> None:
        """Put the variance with splats into the film; write the per-strategy images when asked.

        The film's sample variance becomes :meth:`renderer.bdpt.BDPT.variance` times the count
        (its sum of squares is set to match), so ``film.variance()`` and the render's
        ``variance`` cover the light-tracing splats too.
        """
        engine = self.engine
        n = film.count[..., None].astype(np.float64)
        if engine.samples > 1 and np.all(film.count == engine.samples):
            camera_mean = film.total / n
            film.total_sq[...] = n * camera_mean * camera_mean + (n - 1.0) * n * engine.variance()
        if self.debug_folder is not None and engine.samples > 0:
            engine.write_strategy_images(self.debug_folder)
