"""The combined renderer as a technique of the render loop (engine: renderer.combined.CombinedRenderer).

One *sample per pixel* of the render loop is one **round** of the main run: the cost of one
BDPT sample per pixel, shared between BDPT and ray bundles as the allocation decided. The
first pass also runs the pilot (inside the time budget). So ``--spp 16`` spends what 16 BDPT
samples per pixel cost, plus the pilot; ``--time 30`` stops after the round that reaches 30 s.
When the render ends, the film holds the combined image and its predicted variance.

Options (``--option KEY=VALUE``): ``weights`` ("prefix" or "seed"), ``objective``,
``pilot_spp``, ``pilot_iterations``, ``min_spp``, ``bdpt_heuristic``, ``pool_bdpt``,
``pool_bundles``, ``pool_specular``, ``reuse_pilot``, and the ray-bundle ``patches``, ``lines``, ``eye_spp``,
``burn_in``, ``first_shot_eye`` (see :class:`renderer.combined.CombinedRenderer`).
"""

from __future__ import annotations

import inspect

import numpy as np

from renderer.combined import CombinedRenderer
from renderer.film import Film
from renderer.kernels.data import KernelScene
from renderer.render import register_technique
from renderer.scene.model import Scene

_OPTIONS = tuple(name for name in inspect.signature(CombinedRenderer).parameters if name not in ("kernel_scene", "seed"))


@register_technique("combined")
class CombinedTechnique:
    """BDPT + ray bundles, weighted per pixel, samples allocated by measured cost."""

    def __init__(self, scene: Scene | None, kernel_scene: KernelScene, **options):
        unknown = sorted(set(options) - set(_OPTIONS))
        if unknown:
            raise ValueError(f"technique 'combined': unknown options {unknown}; known: {', '.join(_OPTIONS)}")
        self.kernel_scene = kernel_scene
        self.options = {k: v for k, v in options.items() if v is not None}
        CombinedRenderer(kernel_scene, **self.options)  # bad options fail before any work
        self.engine: CombinedRenderer | None = None

    def compile(self) -> None:
        """Compile (or load) the BDPT and ray-bundle kernels."""
        CombinedRenderer(self.kernel_scene, **self.options).compile()

    def render_pass(self, film: Film, seed: int, sample_start: int, n_samples: int) -> int:
        """Run ``n_samples`` rounds (the pilot and the allocation before the first); returns rays and lines."""
        if self.engine is None or self.engine.seed != seed:
            if sample_start != 0:
                raise ValueError("technique 'combined': rounds must run in order from 0")
            self.engine = CombinedRenderer(self.kernel_scene, seed=seed, **self.options)
            self.engine.plan()
        if sample_start != self.engine.rounds:
            raise ValueError(f"technique 'combined': next round is {self.engine.rounds}, asked for {sample_start}")
        before = self._work()
        self.engine.run_rounds(n_samples)
        return self._work() - before

    def _work(self) -> int:
        engine = self.engine
        return engine.bdpt.rays + (engine.bundles.lines_cast if engine.bundles is not None else 0)

    def finish(self, film: Film) -> None:
        """Put the combined image and its predicted variance into the film (one sample per round)."""
        engine = self.engine
        if engine is None or engine.rounds == 0:
            return
        n = engine.rounds
        mean, variance = engine.images()["combined"], engine.predicted_variance()
        film.total[...] = mean * n
        film.total_sq[...] = n * mean * mean + (n - 1) * n * variance if n > 1 else mean * mean
        film.count[...] = n
        film.splat[...] = 0.0
        film.light_paths = 0
        film.bad_samples = engine.bad_samples
        if not np.all(np.isfinite(film.total)):
            raise ValueError("technique 'combined': the combined image has non-finite pixels")
