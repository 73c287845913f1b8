"""How good could the combined renderer be? The allocation's optimum on measured errors: a bound.

The combined renderer (docs/combined.md) allocates BDPT samples per pixel and ray-bundle
iterations from a pilot's variance estimates. This script asks what the same allocation
problem (eq. C.2, :func:`misseries.allocation.pixels.solve_pixels`) gives when its inputs
are *measured* instead, per scene, at equal time:

* BDPT: ``--seconds`` of one-sample images at every pixel; per pixel the per-sample
  variance of the smooth class (what ray bundles also render), its splats' part (which
  falls with the mean count, eq. C.1a) and what the specular class adds
  (``var(S + D) - var(S)``), from the spread over the images;
* ray bundles: three chains, as the combined renderer's main run has them, for ``--seconds`` with their
  set-up; the error of their image plus BDPT's specular mean against the reference (less
  that mean's known noise) at half time and at the end, fitted per pixel as
  ``F + V / M``: a *floor* ``F`` no iteration removes (patch discretization, the fixed
  first shot) and a variance ``V`` per iteration.

Everything is in relMSE units (``/ (ref^2 + 0.01)``) pooled over ``--radius`` pixels. The
bound is the allocation's optimum for ``--seconds`` less the chain's set-up and a pilot of
``--pilot-share`` of the time, with the measured costs. It is optimistic: the inputs are
known exactly, the specular mean and the errors come from the reference. It is a limit
of the method, not a render; how far the combined renderer's result lies above it is what
its pilot's estimates (and its pilot's time) cost.

Last line: ``combined_bound_vs_best_single=<max over scenes of the bound / min(BDPT,
ray bundles)>`` and the per-scene ratios; the singles are the BDPT image and the chain's own
image (three chains, as in the combined renderer and the ``raybundle`` technique), each
after the full ``--seconds``.

    python examples/combined_bound.py [--seconds 30] [--scenes cornell-box,...] [--pilot-share 0.2]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from misseries.allocation.pixels import PixelVarianceModel, solve_pixels
from renderer.combined import BDPTImages, CombinedRenderer, box_filter
from renderer.compare import RELMSE_EPSILON, relmse
from renderer.kernels.combined import DIRECT, EMISSION, SMOOTH, SPECULAR
from renderer.kernels.data import prepare_scene
from renderer.raybundle import RayBundleIteration
from renderer.scene import builtin

PATCHES = 10_000  # the combined bench's
TINY = 1e-12


def relative(image: np.ndarray, reference: np.ndarray, radius: int) -> np.ndarray:
    """Per-pixel relMSE-unit value of a per-channel quantity [H, W, 3], pooled over ``radius``."""
    return box_filter((image / (reference**2 + RELMSE_EPSILON)).mean(axis=2), radius)


def measure_bdpt(kernel_scene, reference, seconds: float, radius: int) -> dict:
    """One-sample BDPT images for ``seconds``: per-sample variances of the classes and the image's error."""
    height, width = reference.shape[:2]
    sums = {key: np.zeros((height, width, 3)) for key in ("S", "D", "E", "SS", "TT", "P", "PP")}
    start, n = time.perf_counter(), 0
    while time.perf_counter() - start < seconds:
        images = BDPTImages(kernel_scene)
        images.counts[:] = n  # image n takes sample index n of every pixel
        images.add(7, np.ones(height * width, dtype=np.int64))
        images.counts[:] = 1
        # the plan's smooth class: the paths of two segments and the longer smooth ones together
        smooth, specular = images.image(SMOOTH) + images.image(DIRECT), images.image(SPECULAR)
        sums["S"] += smooth
        sums["D"] += specular
        sums["E"] += images.image(EMISSION)
        sums["SS"] += smooth * smooth
        sums["TT"] += (smooth + specular) ** 2
        splats = images.splat_image(SMOOTH) + images.splat_image(DIRECT)
        sums["P"] += splats
        sums["PP"] += splats * splats
        n += 1
    elapsed = time.perf_counter() - start
    smooth, specular, emission = sums["S"] / n, sums["D"] / n, sums["E"] / n
    var_smooth = (sums["SS"] / n - smooth**2) * n / (n - 1)
    var_both = (sums["TT"] / n - (smooth + specular) ** 2) * n / (n - 1)
    var_s = relative(var_smooth, reference, radius)
    var_splats = relative((sums["PP"] / n - (sums["P"] / n) ** 2) * n / (n - 1), reference, radius)
    return dict(spp=n, cost=elapsed / (n * height * width), var_smooth=var_s, var_splats=np.minimum(var_splats, var_s),
                var_specular=np.maximum(relative(var_both, reference, radius) - var_s, 0.0),
                specular=specular, specular_noise=relative(np.maximum(var_both - var_smooth, 0.0), reference, radius) / n,
                error=relative((smooth + specular + emission - reference) ** 2, reference, radius))


def measure_bundles(kernel_scene, reference, seconds: float, radius: int, specular, specular_noise) -> dict:
    """Three chains for ``seconds`` (set-up included); the error at half time and at the end, fitted as F + V / M."""
    start = time.perf_counter()
    chain = RayBundleIteration(kernel_scene, seed=11, patches=PATCHES)
    setup = time.perf_counter() - start
    chain.run_burn_in()
    iterating = time.perf_counter()

    def error_until(deadline: float) -> tuple[int, np.ndarray]:
        chain.iterate(1)  # at least one, so that the two lengths differ
        while time.perf_counter() - start < deadline:
            chain.iterate(1)
        squared = relative((chain.image + specular - reference) ** 2, reference, radius)
        return chain.iterations, np.maximum(squared - specular_noise, 0.0)

    half, error_half = error_until(0.5 * seconds)
    full, error_full = error_until(seconds)
    per_iteration = np.maximum((error_half - error_full) / (1.0 / half - 1.0 / full), TINY)
    return dict(setup=setup, iterations=full, cost=(time.perf_counter() - iterating) / full,
                variance=per_iteration, floor=np.maximum(error_full - per_iteration / full, 0.0),
                relmse=relmse(chain.image, reference))


def bound(bdpt: dict, bundles: dict, budget: float) -> tuple[float, float, float]:
    """The allocation's optimum for ``budget`` seconds: (relMSE, BDPT spp, iterations)."""
    var_smooth = np.maximum(bdpt["var_smooth"].ravel(), TINY)
    model = PixelVarianceModel(1.0 / var_smooth, 1.0 / bundles["variance"].ravel(), None, bdpt["var_specular"].ravel(),
                               bundles["floor"].ravel(), bdpt["var_splats"].ravel())  # at most var_smooth
    found = solve_pixels(model, bdpt["cost"], bundles["cost"], budget, tolerance=1e-5)
    return float(model.pixel_variances(found.counts).mean()), float(found.sampler_counts.mean()), found.iterations


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0, help="equal time per technique (default: %(default)s)")
    parser.add_argument("--scenes", default="cornell-box,cornell-glossy,cornell-caustic,room")
    parser.add_argument("--pilot-share", type=float, default=0.2, help="share of the time charged for a pilot "
                        "(default: %(default)s, the combined renderer's)")
    parser.add_argument("--radius", type=int, default=4, help="pooling radius of the measured errors (default: %(default)s)")
    args = parser.parse_args()
    if not (args.seconds > 0 and 0 <= args.pilot_share < 1 and args.radius >= 0):
        parser.error("--seconds must be positive, --pilot-share in [0, 1), --radius non-negative")
    ratios = {}
    for name in [n.strip() for n in args.scenes.split(",") if n.strip()]:
        kernel_scene, reference = prepare_scene(builtin.load_builtin(name))[0], builtin.reference(name)
        CombinedRenderer(kernel_scene, patches=PATCHES).compile()  # the kernels' compile is not timed
        bdpt = measure_bdpt(kernel_scene, reference, args.seconds, args.radius)
        bundles = measure_bundles(kernel_scene, reference, args.seconds, args.radius, bdpt["specular"],
                                  bdpt["specular_noise"])
        best = min(float(bdpt["error"].mean()), bundles["relmse"])
        value, spp, iterations = bound(bdpt, bundles, args.seconds * (1.0 - args.pilot_share) - bundles["setup"])
        ratios[name] = value / best
        print(f"{name}: BDPT {bdpt['spp']} spp relMSE {bdpt['error'].mean():.4g} (per sample: smooth "
              f"{bdpt['var_smooth'].mean():.3g}, specular adds {bdpt['var_specular'].mean():.3g}); ray bundles "
              f"{bundles['iterations']} iterations relMSE {bundles['relmse']:.4g} (set-up {bundles['setup']:.1f} s; "
              f"fit: floor {bundles['floor'].mean():.3g}, per iteration {bundles['variance'].mean():.3g})", flush=True)
        print(f"  bound with a {args.pilot_share:.0%} pilot: relMSE {value:.4g} = {ratios[name]:.3f} x the best single "
              f"(BDPT {spp:.1f} spp, {iterations:.0f} iterations)", flush=True)
    per_scene = " ".join(f"{name.replace('-', '_')}={ratio:.3f}" for name, ratio in ratios.items())
    print(f"combined_bound_vs_best_single={max(ratios.values()):.3f} {per_scene}")


if __name__ == "__main__":
    main()
