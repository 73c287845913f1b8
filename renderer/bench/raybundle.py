"""Ray-bundle iteration: speed, equal-time error against path tracing and BDPT, patch counts.

1. *Speed*: iterations per second on cornell-box at ``--patches`` (25,000) patches and
   ``--lines`` lines per axis (the engine's default unless given), and at 512^2 lines (the
   issue's reference resolution), compile and set-up excluded (timed apart).
2. *Equal time*: ray bundles, the path tracer and BDPT (when its technique is registered)
   render each scene for the same ``--seconds``; relMSE against Mitsuba's reference.
3. *Patch counts* (``--patch-study``): cornell-box and room at three patch counts, on an
   image ``--study-factor`` times smaller per axis (against the box-averaged reference, which
   is exact for a box filter), each iterated for ``--study-seconds`` in two independent
   halves: relMSE, the mean error of block means (16x16 pixels of the full image), and the
   cross term of the halves' errors, whose expectation is the squared bias alone: the floor
   the patch discretization leaves.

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
    parser.add_argument("--lines", type=int, default=None,
                        help="lines per axis of a bundle (default: the engine's, about one line per patch)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default: %(default)s)")
    parser.add_argument("--patch-study", action="store_true", help="also run the three-patch-count study")
    parser.add_argument("--study-counts", default="1,2500,25000",
                        help="patch counts of the study, raised to one per triangle (default: %(default)s)")
    parser.add_argument("--study-scenes", default="cornell-box,room", help="scenes of the study (default: %(default)s)")
    parser.add_argument("--study-seconds", type=float, default=120.0, help="iteration time per patch count (default: %(default)s)")
    parser.add_argument("--study-lines", type=int, default=256, help="lines per axis in the study (default: %(default)s)")
    parser.add_argument("--study-factor", type=int, default=4, help="image size divisor in the study (default: %(default)s)")


def block_means(image: np.ndarray, block: int = BLOCK) -> np.ndarray:
    """Means of ``block x block`` pixel blocks (a partial last row / column of blocks is dropped)."""
    h, w = (image.shape[0] // block) * block, (image.shape[1] // block) * block
    return image[:h, :w].reshape(h // block, block, w // block, block, 3).mean(axis=(1, 3))


def block_error(image: np.ndarray, reference: np.ndarray, block: int = BLOCK) -> float:
    """Mean over blocks and channels of ``|mean_b(image) - mean_b(ref)| / (mean_b(ref) + 0.01)``."""
    ref = block_means(reference, block)
    return float(np.mean(np.abs(block_means(image, block) - ref) / (ref + 0.01)))


def _techniques() -> list[str]:
    from renderer.render import available_techniques

    return [t for t in ("raybundle", "path", "bdpt") if t in available_techniques()]


ISSUE_LINES = 512  # the line resolution the iteration rate is also reported at, whatever the default


def _speed(args) -> dict:
    """Iteration rates at the chosen lines and at ``ISSUE_LINES`` (measured once if they agree)."""
    from renderer.kernels.data import prepare_scene
    from renderer.raybundle import RayBundleIteration
    from renderer.scene.builtin import load_builtin

    kernel_scene, _ = prepare_scene(load_builtin("cornell-box"))
    start = time.perf_counter()
    RayBundleIteration(kernel_scene, patches=kernel_scene.mesh.triangles.shape[0], lines=2, eye_spp=1,
                       burn_in=0).step()
    compile_seconds = time.perf_counter() - start

    def rate(lines):
        engine = RayBundleIteration(kernel_scene, patches=args.patches, lines=lines, burn_in=0, seed=args.seed)
        engine.iterate(2)
        n, start = 0, time.perf_counter()
        while time.perf_counter() - start < 10.0:
            engine.iterate(1)
            n += 1
        per_second = n / (time.perf_counter() - start)
        print(f"cornell-box: {engine.patches.n_patches} patches, {engine.lines}^2 lines ({engine.lines_cast // engine.steps} "
              f"inside the disk), {engine.eye_spp} eye samples/pixel: {per_second:.2f} iterations/s "
              f"(set-up {engine.setup_seconds:.2f} s, compile or cache load {compile_seconds:.2f} s)", flush=True)
        return per_second, engine.lines

    per_second, lines = rate(args.lines)
    at_issue_lines = per_second if lines == ISSUE_LINES else rate(ISSUE_LINES)[0]
    return {"raybundle_iterations_per_s": per_second, f"raybundle_iterations_per_s_{ISSUE_LINES}": at_issue_lines}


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


def cross_relmse(first: np.ndarray, second: np.ndarray, reference: np.ndarray) -> float:
    """``mean((A - ref)(B - ref) / (ref^2 + 0.01))`` of two independent renders A, B.

    Its expectation is the squared bias alone (the renders' noises are independent and of
    mean zero), plus the reference's own relMSE: the floor the discretization leaves.
    """
    return float(np.mean((first - reference) * (second - reference) / (reference * reference + 0.01)))


def cross_block_relmse(first: np.ndarray, second: np.ndarray, reference: np.ndarray, block: int = BLOCK) -> float:
    """:func:`cross_relmse` of the block means: the converged image's squared block-mean error."""
    return cross_relmse(block_means(first, block), block_means(second, block), block_means(reference, block))


def downsampled(scene, reference: np.ndarray, factor: int):
    """``scene`` with a camera ``factor`` times smaller per axis, and the box-averaged reference.

    With a box filter, a pixel of the small image is the mean over ``factor^2`` pixels of
    the large one, so the two references agree exactly in expectation.
    """
    cam = scene.camera
    if cam.width % factor or cam.height % factor:
        raise ValueError(f"--study-factor: {factor} does not divide the image size {cam.width} x {cam.height}")
    small = scene._replace(camera=cam._replace(width=cam.width // factor, height=cam.height // factor))
    h, w = cam.height // factor, cam.width // factor
    return small, reference.reshape(h, factor, w, factor, 3).mean(axis=(1, 3))


def _patch_study(args) -> None:
    from renderer.compare import relmse
    from renderer.kernels.data import prepare_scene
    from renderer.raybundle import RayBundleIteration
    from renderer.scene.builtin import load_builtin, reference

    counts = [int(c) for c in args.study_counts.split(",")]
    print(f"# patch study: image / {args.study_factor} per axis (reference box-averaged), {args.study_lines}^2 "
          f"lines, two independent halves of {args.study_seconds / 2:.0f} s per patch count", flush=True)
    for name in args.study_scenes.split(","):
        scene, ref = downsampled(load_builtin(name), reference(name), args.study_factor)
        kernel_scene, _ = prepare_scene(scene)
        for count in counts:
            count = max(count, len(kernel_scene.mesh.triangles))  # at least one patch per triangle
            halves = []
            for half in range(2):
                engine = RayBundleIteration(kernel_scene, patches=count, lines=args.study_lines,
                                            seed=args.seed + 1000 * half)
                start = time.perf_counter()
                while time.perf_counter() - start < args.study_seconds / 2:
                    engine.iterate(8)
                halves.append(engine)
            image = 0.5 * (halves[0].image + halves[1].image)
            block = BLOCK // args.study_factor
            floor = cross_relmse(halves[0].image, halves[1].image, ref)
            block_floor = cross_block_relmse(halves[0].image, halves[1].image, ref, block)
            print(f"{name:12s} {engine.patches.n_patches:6d} patches, {halves[0].iterations + halves[1].iterations:6d} "
                  f"iterations: relMSE {relmse(image, ref):.4g}, block error {block_error(image, ref, block):.4g}; "
                  f"converged (cross terms): relMSE {floor:.3g}, block relMSE {block_floor:.3g}", flush=True)


def run(args) -> dict:
    from renderer.scene.builtin import NAMES

    names = [n.strip() for n in args.scenes.split(",") if n.strip()]
    for name in names:
        if name not in NAMES:
            raise ValueError(f"bench raybundle: unknown scene '{name}'; choose from {', '.join(NAMES)}")
    print(f"# NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS', 'default')}, cpus={os.cpu_count()}, "
          f"techniques: {', '.join(_techniques())}", flush=True)
    rates = _speed(args)
    table = _equal_time(args, names)
    if args.patch_study:
        _patch_study(args)
    figures = {}
    if ("cornell-box", "path") in table:
        figures["raybundle_vs_path_diffuse"] = table["cornell-box", "raybundle"] / table["cornell-box", "path"]
    figures.update(rates)
    for name in names:
        for other in ("path", "bdpt"):
            if (name, other) in table:
                key = f"{name.replace('-', '_')}_raybundle_vs_{other}"
                figures[key] = table[name, "raybundle"] / table[name, other]
    return figures
