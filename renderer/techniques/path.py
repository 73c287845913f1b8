"""The path tracer as a technique of the render loop (kernels in renderer.kernels.path)."""

from __future__ import annotations

import numpy as np

from renderer.film import Film
from renderer.kernels.data import KernelScene
from renderer.kernels.packet import LANES
from renderer.kernels.path import render_pass
from renderer.render import register_technique
from renderer.scene.model import Scene


@register_technique("path")
class PathTechnique:
    """Unidirectional path tracing with NEE and power-heuristic MIS (Mitsuba's ``path``)."""

    pass_granularity = LANES  # a pixel's samples go through the BVH in packets of this many

    def __init__(self, scene: Scene, kernel_scene: KernelScene, **options):
        if options:
            raise ValueError(f"technique 'path': unknown options {sorted(options)}")
        self.kernel_scene = kernel_scene

    def compile(self) -> None:
        """Compile (or load from the cache) the kernel with a pass of zero samples."""
        cam = self.kernel_scene.camera
        self.render_pass(Film(cam.width, cam.height), 0, 0, 0)

    def render_pass(self, film: Film, seed: int, sample_start: int, n_samples: int) -> int:
        """Add ``n_samples`` samples per pixel to ``film``; returns the number of rays traced."""
        n_pixels = film.width * film.height
        bad = np.zeros(n_pixels, dtype=np.int64)
        rays = np.zeros(n_pixels, dtype=np.int64)
        render_pass(self.kernel_scene, np.uint64(seed), sample_start, n_samples, film.total, film.total_sq,
                    film.count, bad, rays)
        film.bad_samples += int(bad.sum())
        return int(rays.sum())
