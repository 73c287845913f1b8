"""Ray-bundle stochastic iteration as a technique of the render loop.

One *sample per pixel* of the render loop is one iteration: its eye image is added to
the film, so the film's mean is the running average of the iterations (the engine is
:class:`renderer.raybundle.RayBundleIteration`). The film's variance image treats the
iterations as independent, which they are not (each starts from the previous state), so
it understates the error; ``RayBundleIteration.variance()`` gives batch-mean variances
instead (``docs/raybundle.md``).

Options (defaults and meanings in :class:`renderer.raybundle.RayBundleIteration` and
``docs/raybundle.md``): ``patches``, ``max_edge``, ``lines``, ``eye_spp``,
``eye_per_iteration``, ``gather`` (``ray`` or ``patch``), ``emission_spp``, ``chains``, ``burn_in``,
``first_shot``, ``first_shot_eye`` and ``first_shot_patch``.
"""

from __future__ import annotations

from renderer.film import Film
from renderer.kernels.data import KernelScene
from renderer.raybundle import RayBundleIteration
from renderer.render import register_technique
from renderer.scene.model import Scene

_OPTIONS = ("patches", "max_edge", "lines", "eye_spp", "eye_per_iteration", "gather", "emission_spp", "chains",
            "burn_in", "first_shot", "first_shot_eye", "first_shot_patch")


@register_technique("raybundle")
class RayBundleTechnique:
    """Global ray-bundle stochastic iteration; one iteration per film sample."""

    def __init__(self, scene: Scene | None, kernel_scene: KernelScene, **options):
        unknown = sorted(set(options) - set(_OPTIONS))
        if unknown:
            raise ValueError(f"technique 'raybundle': unknown options {unknown}; known: {', '.join(_OPTIONS)}")
        self.kernel_scene = kernel_scene
        self.options = {k: v for k, v in options.items() if v is not None}
        self.engine: RayBundleIteration | None = None

    def compile(self) -> None:
        """Compile (or load) the kernels by building a tiny iteration and running one step."""
        probe = RayBundleIteration(self.kernel_scene, patches=len(self.kernel_scene.mesh.triangles), lines=2,
                                   eye_spp=1, burn_in=0)
        probe.step()

    def render_pass(self, film: Film, seed: int, sample_start: int, n_samples: int) -> int:
        """Run ``n_samples`` iterations into ``film``; returns the number of lines cast."""
        if self.engine is None or self.engine.seed != seed:
            if sample_start != 0:
                raise ValueError("technique 'raybundle': iterations must run in order from 0")
            self.engine = RayBundleIteration(self.kernel_scene, seed=seed, **self.options)
        if sample_start != self.engine.iterations:
            raise ValueError(f"technique 'raybundle': next iteration is {self.engine.iterations}, "
                             f"asked for {sample_start}")
        before = self.engine.lines_cast
        film.bad_samples += self.engine.iterate(n_samples, film)
        return self.engine.lines_cast - before
