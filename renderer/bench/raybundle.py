"""Ray-bundle iteration: speed, equal-time error against path tracing and BDPT, patch counts.

1. *Speed*: iterations per second on cornell-box at ``--patches`` (25,000) patches and
   ``--lines`` (512) lines per axis, compile and set-up excluded (timed apart).
2. *Equal time*: ray bundles, the path tracer and BDPT (when its technique is registered)
   render each scene for the same ``--seconds``; relMSE against Mitsuba's reference.
3. *Patch counts* (``--patch-study``): cornell-box and room at three patch counts, each
   iterated for ``--study-seconds``: relMSE, the mean error of 16x16 block means, and the
   part of the relMSE that noise explains (from batch-mean variances); what remains is the
   patch discretization's floor.

Final line: ``raybundle_vs_path_diffuse=<relMSE ray bundle / relMSE path on cornell-box>``
plus the per-scene ratios and the iteration rate.
"""

from __future__ import annotations

import os
import time

import numpy as np

DESCRIPTION = "ray bundles: iterations/s, equal-time relMSE vs path and BDPT, error at three patch counts"
BLOCK = 16


def add_arguments(parser) -> None:
    parser.add_argument("--seconds", type=float, default=30.0, help="equal-time budget per scene and technique (default: %(default)s)")
    parser.add_argument("--scenes", default="cornell-box,cornell-glossy,room", help="comma-separated built-in scenes (default: %(default)s)")
    parser.add_argument("--patches", type=int, default=25_000, help="patch count (default: %(default)s)")
    parser.add_argument("--lines", type=int, default=512, help="lines per axis of a bundle (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default: %(default)s)")
    parser.add_argument("--patch-study", action="store_true", help="also run the three-patch-count study")
    parser.add_argument("--study-counts", default="1500,6000,25000", help="patch counts of the study (default: %(default)s)")
    parser.add_argument("--study-seconds", type=float, default=60.0, help="iteration time per study run (default: %(default)s)")


def block_error(image: np.ndarray, reference: np.ndarray, block: int = BLOCK) -> float:
    """Mean over blocks and channels of ``|mean_b(image) - mean_b(ref)| / (mean_b(ref) + 0.01)``."""
    h, w = (reference.shape[0] // block) * block, (reference.shape[1] // block) * block

    def means(x):
        return x[:h, :w].reshape(h // block, block, w // block, block, 3).mean(axis=(1, 3))

    ref = means(reference)
    return float(np.mean(np.abs(means(image) - ref) / (ref + 0.01)))


def noise_relmse(variance: np.ndarray, reference: np.ndarray) -> float:
    """The part of the relMSE that the variance of the mean explains: mean of var / (ref^2 + 0.01)."""
    return float(np.mean(variance / (reference * reference + 0.01)))


def _techniques() -> list[str]:
    from renderer.render import available_techniques

    return [t for t in ("raybundle", "path", "bdpt") if t in available_techniques()]


def _speed(args) -> float:
    from renderer.kernels.data import prepare_scene
    from renderer.raybundle import RayBundleIteration
    from renderer.scene.builtin import load_builtin

    kernel_scene, _ = prepare_scene(load_builtin("cornell-box"))
    start = time.perf_counter()
    RayBundleIteration(kernel_scene, patches=kernel_scene.mesh.triangles.shape[0], lines=2, eye_spp=1,
                       burn_in=0).step()
    compile_seconds = time.perf_counter() - start
    engine = RayBundleIteration(kernel_scene, patches=args.patches, lines=args.lines, burn_in=0, seed=args.seed)
    engine.iterate(2)
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < 10.0:
        engine.iterate(1)
        n += 1
    rate = n / (time.perf_counter() - start)
    print(f"cornell-box: {engine.patches.n_patches} patches, {args.lines}^2 lines ({engine.lines_cast // engine.steps} "
          f"inside the disk), {engine.eye_spp} eye samples/pixel: {rate:.2f} iterations/s "
          f"(set-up {engine.setup_seconds:.2f} s, compile or cache load {compile_seconds:.2f} s)", flush=True)
    return rate


def _equal_time(args, names: list[str]) -> dict:
    from renderer.compare import relmse
    from renderer.render import render
    from renderer.scene.builtin import load_builtin, reference

    techniques = _techniques()
    options = {"raybundle": {"patches": args.patches, "lines": args.lines}}
    table = {}
    for name in names:
        scene, ref = load_builtin(name), reference(name)
        for technique in techniques:
            result = render(scene, technique=technique, seconds=args.seconds, seed=args.seed, progress=False,
                            **options.get(technique, {}))
            error = relmse(result.image, ref)
            table[name, technique] = error
            print(f"{name:15s} {technique:10s} {result.spp:6d} spp/iterations in {result.seconds:6.1f} s: "
                  f"relMSE {error:.4g}, block error {block_error(result.image, ref):.4g}", flush=True)
    return table


def _patch_study(args) -> None:
    from renderer.compare import relmse
    from renderer.kernels.data import prepare_scene
    from renderer.raybundle import RayBundleIteration
    from renderer.scene.builtin import load_builtin, reference

    counts = [int(c) for c in args.study_counts.split(",")]
    for name in ("cornell-box", "room"):
        kernel_scene, _ = prepare_scene(load_builtin(name))
        ref = reference(name)
        for count in counts:
            engine = RayBundleIteration(kernel_scene, patches=count, lines=args.lines, seed=args.seed)
            start = time.perf_counter()
            while time.perf_counter() - start < args.study_seconds:
                engine.iterate(8)
            image, noise = engine.image, noise_relmse(engine.variance(), ref)
            error = relmse(image, ref)
            print(f"{name:12s} {engine.patches.n_patches:6d} patches, {engine.iterations:5d} iterations: relMSE "
                  f"{error:.4g} (noise {noise:.4g}, floor {error - noise:.4g}), block error "
                  f"{block_error(image, ref):.4g}", flush=True)


def run(args) -> dict:
    from renderer.scene.builtin import NAMES

    names = [n.strip() for n in args.scenes.split(",") if n.strip()]
    for name in names:
        if name not in NAMES:
            raise ValueError(f"bench raybundle: unknown scene '{name}'; choose from {', '.join(NAMES)}")
    print(f"# NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS', 'default')}, cpus={os.cpu_count()}, "
          f"techniques: {', '.join(_techniques())}", flush=True)
    rate = _speed(args)
    table = _equal_time(args, names)
    if args.patch_study:
        _patch_study(args)
    figures = {}
    if ("cornell-box", "path") in table:
        figures["raybundle_vs_path_diffuse"] = table["cornell-box", "raybundle"] / table["cornell-box", "path"]
    figures["raybundle_iterations_per_s"] = rate
    for name in names:
        for other in ("path", "bdpt"):
            if (name, other) in table:
                key = f"{name.replace('-', '_')}_raybundle_vs_{other}"
                figures[key] = table[name, "raybundle"] / table[name, other]
    return figures
