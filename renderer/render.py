"""Python rendering API: ``render(scene, technique, spp | seconds) -> RenderResult``.

The loop renders in passes of a few samples per pixel. Sample ``s`` of pixel ``p`` always
uses the random numbers of (seed, p, s), so the image is the same however the samples are
cut into passes and whatever the thread count. A time budget or Ctrl-C ends the render
after the current pass and returns the image so far (``interrupted`` tells which).

Techniques plug in through a registry: a class registered with
:func:`register_technique` is built as ``cls(scene, kernel_scene, **options)`` and must
offer ``compile()`` (warm-up) and ``render_pass(film, seed, sample_start, n_samples) ->
rays traced``; it may offer ``finish(film)``, called once after the last pass (e.g. to
write debug outputs), and ``pass_granularity``, a number of samples that passes should be
a multiple of (the path tracer traces the samples of a pixel in packets of four: a pass of
five samples pays for two packets). Unknown names are imported from
``renderer.techniques.<name>``.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
import threading
import time
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from renderer.film import Film
from renderer.kernels.data import KernelScene, prepare_scene
from renderer.scene.model import Scene

_TECHNIQUES: dict[str, type] = {}
_TARGET_PASS_SECONDS = 0.5  # passes this long keep the progress bar and Ctrl-C responsive
COMPILE_NOTICE_SECONDS = 3.0  # a warm-up longer than this is numba compiling: say so
DEFAULT_SPP = 16


def register_technique(name: str):
    """Class decorator: make the technique available as ``render(..., technique=name)``."""

    def decorate(cls):
        _TECHNIQUES[name] = cls
        return cls

    return decorate


def technique_class(name: str) -> type:
    """The class registered under ``name`` (importing ``renderer.techniques.<name>``)."""
    if name not in _TECHNIQUES and name.isidentifier():
        try:
            importlib.import_module(f"renderer.techniques.{name}")
        except ModuleNotFoundError as error:
            if error.name != f"renderer.techniques.{name}":
                raise
    if name not in _TECHNIQUES:
        raise ValueError(f"technique: unknown technique {name!r}; available: {', '.join(available_techniques())}")
    return _TECHNIQUES[name]


def available_techniques() -> list[str]:
    """Names of the techniques that can be loaded."""
    import renderer.techniques as package

    names = set(_TECHNIQUES) | {m.name for m in pkgutil.iter_modules(package.__path__)}
    return sorted(names)


@dataclass
class RenderResult:
    """A finished (or interrupted) render.

    ``image`` is the mean radiance [H, W, 3] (row 0 at the top), ``variance`` the variance
    of each pixel's mean (so ``sqrt(variance)`` is its standard error), ``spp`` the samples
    per pixel done, ``seconds`` the rendering wall time without ``compile_seconds`` (numba
    compile or cache load) and ``bvh_seconds``; ``interrupted`` is True when a time budget
    or Ctrl-C stopped the render early.
    """

    image: np.ndarray
    variance: np.ndarray
    spp: int
    seconds: float
    compile_seconds: float
    bvh_seconds: float
    rays: int
    bad_samples: int
    interrupted: bool
    technique: str
    seed: int
    film: Film

    @property
    def stderr(self) -> np.ndarray:
        """Standard error of each pixel's mean."""
        return np.sqrt(self.variance)

    @property
    def samples_per_second(self) -> float:
        """Pixel samples per second of rendering time."""
        return self.spp * self.film.width * self.film.height / self.seconds if self.seconds > 0 else 0.0

    @property
    def rays_per_second(self) -> float:
        """Rays (camera, extension and shadow) per second of rendering time."""
        return self.rays / self.seconds if self.seconds > 0 else 0.0


def _compile(engine, technique: str, notice: bool) -> None:
    """``engine.compile()``; with ``notice``, a line on stderr once it has run for ``COMPILE_NOTICE_SECONDS``.

    From a warm numba cache the warm-up takes a second or two; on a fresh install (or after
    a change to the kernels) numba compiles them first, from about 20 s (path) to two
    minutes (combined) with nothing else on the screen.
    """
    if not notice:
        engine.compile()
        return
    message = (f"renderer: compiling the {technique} kernels (the first run after an install or a change; "
               "numba caches them for the next runs) ...")
    timer = threading.Timer(COMPILE_NOTICE_SECONDS, lambda: print(message, file=sys.stderr, flush=True))
    timer.daemon = True
    timer.start()
    try:
        engine.compile()
    finally:
        timer.cancel()


def pass_size(wanted: int, limit: int | None, granularity: int) -> int:
    """Samples of the next pass: ``wanted`` cut to a multiple of ``granularity``, never above ``limit``.

    ``limit`` (None: no limit) is what the sample or time budget still allows. Below one
    granularity the pass takes a whole one when the budget allows it, else what is left.
    """
    n = wanted if limit is None else min(wanted, limit)
    if n >= granularity:
        return n - n % granularity
    if limit is None or limit >= granularity:
        return granularity
    return n


def render(scene: Scene | KernelScene, technique: str = "path", spp: int | None = None,
           seconds: float | None = None, seed: int = 0, progress: bool = True, **options) -> RenderResult:
    """Render ``scene`` with ``technique`` for ``spp`` samples per pixel or ``seconds`` of time.

    With neither given, ``DEFAULT_SPP`` samples are taken; with both, whichever ends first.
    Extra keyword ``options`` go to the technique.
    """
    if spp is not None and (int(spp) != spp or spp < 1):
        raise ValueError(f"render: spp must be a positive integer, got {spp!r}")
    if seconds is not None and not seconds > 0:
        raise ValueError(f"render: seconds must be positive, got {seconds!r}")
    if int(seed) != seed or not 0 <= seed < 2**63:
        raise ValueError(f"render: seed must be a non-negative integer, got {seed!r}")
    if spp is None and seconds is None:
        spp = DEFAULT_SPP
    cls = technique_class(technique)
    if isinstance(scene, KernelScene):
        kernel_scene, bvh_seconds, source = scene, 0.0, None
    else:
        kernel_scene, bvh_seconds = prepare_scene(scene)
        source = scene
    engine = cls(source, kernel_scene, **options)
    start = time.perf_counter()
    _compile(engine, technique, notice=progress)
    compile_seconds = time.perf_counter() - start
    cam = kernel_scene.camera
    film = Film(cam.width, cam.height)
    done, rays, interrupted = 0, 0, False
    pass_spp, elapsed = 1, 0.0
    granularity = int(getattr(engine, "pass_granularity", 1))
    bar = tqdm(total=spp if spp is not None else float(seconds), disable=not progress, leave=False,
               unit="spp" if spp is not None else "s", desc=f"{technique}")
    start = time.perf_counter()
    try:
        while spp is None or done < spp:
            limit = None if spp is None else spp - done
            if seconds is not None:
                remaining = seconds - elapsed
                if remaining <= 0.0:
                    interrupted = spp is not None
                    break
                if done > 0:
                    in_time = max(1, int(remaining / (elapsed / done)))
                    limit = in_time if limit is None else min(limit, in_time)
            n = pass_size(pass_spp, limit, granularity)
            pass_start = time.perf_counter()
            rays += engine.render_pass(film, int(seed), done, n)
            done += n
            pass_seconds = time.perf_counter() - pass_start
            elapsed = time.perf_counter() - start
            bar.update(n if spp is not None else min(pass_seconds, bar.total - bar.n))
            pass_spp = max(1, min(4 * n, int(n * _TARGET_PASS_SECONDS / max(pass_seconds, 1e-9))))
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
    elapsed = time.perf_counter() - start
    finish = getattr(engine, "finish", None)
    if finish is not None:
        finish(film)
    done = film.samples_per_pixel()
    return RenderResult(film.mean(), film.variance(), done, elapsed, compile_seconds, bvh_seconds, rays,
                        film.bad_samples, interrupted, technique, int(seed), film)
