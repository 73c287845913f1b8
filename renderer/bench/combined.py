"""The combined renderer at equal time against its parts, the path tracer and Mitsuba 3.

Every technique renders every scene for the same ``--seconds`` (the combined renderer's
pilot and the ray bundles' set-up included; numba compile and BVH excluded for all): path,
BDPT, ray bundles and the combined renderer with each weighting of ``--weights``; Mitsuba 3's
``path`` for the same seconds when it is installed (``speed`` part's child process). relMSE
against the references. The combined renderer's line also gives where its time went: the ray
bundles' set-up (patches, eye samples, first shot), the pilot, the allocation and the main
run (compile apart). ``--binning N`` renders films ``N`` times smaller per axis against the
box-averaged references (a quick run; Mitsuba is then not run). With ``--bias`` the combined renderer also renders each scene twice more,
independently, for ``--bias-seconds``: the cross term of the two errors estimates the
squared bias alone (``renderer.bench.raybundle.cross_relmse``): the seed weighting's bias,
next to the prefix weighting's, which is the ray bundles' discretization floor.

``--seeds N`` renders every technique (Mitsuba apart) N times per scene, on seeds ``--seed`` to
``--seed + N - 1``, and compares the means of their relMSE: a single 30 s render's relMSE
spreads by 20-30% between seeds on cornell-box (docs/combined-history.md, sixteenth session),
which a ratio of one render each cannot tell from a change. Each scene's line then also gives
the ratio's standard error (delta method, from the spread of each technique's relMSE over
its seeds).

Final line: ``combined_vs_best_single=<max over scenes of relMSE combined / min(relMSE bdpt,
relMSE raybundle)>`` for the first weighting of ``--weights``, then per scene the ratios to
BDPT, ray bundles, path and Mitsuba (and, with ``--seeds`` above 1, ``<scene>_vs_best_single_se``),
and the seconds of the ray-bundle set-up and the pilot.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

import numpy as np

DESCRIPTION = "combined renderer: equal-time relMSE vs BDPT, ray bundles, path and Mitsuba 3; seed-weight bias"
SINGLES = ("path", "bdpt", "raybundle")


def add_arguments(parser) -> None:
    parser.add_argument("--seconds", type=float, default=30.0,
                        help="equal-time budget per scene and technique (default: %(default)s, the issue's; 120 for its long figure)")
    parser.add_argument("--scenes", default="cornell-box,cornell-glossy,cornell-caustic,room",
                        help="comma-separated built-in scenes (default: %(default)s)")
    parser.add_argument("--weights", default="prefix,seed", help="weightings of the combined renderer, the first is "
                        "the headline (default: %(default)s)")
    parser.add_argument("--patches", type=int, default=10_000, help="ray-bundle patches (default: %(default)s)")
    parser.add_argument("--lines", type=int, default=None,
                        help="ray-bundle lines per axis (default: the engine's, about one line per patch)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default: %(default)s)")
    parser.add_argument("--seeds", type=int, default=1, help="renders per technique and scene, on consecutive seeds "
                        "from --seed; the figures are the means of their relMSE (default: %(default)s)")
    parser.add_argument("--no-mitsuba", action="store_true", help="do not run Mitsuba 3 even when installed")
    parser.add_argument("--bias", action="store_true", help="also estimate each weighting's bias from two renders")
    parser.add_argument("--bias-seconds", type=float, default=60.0, help="seconds of each bias render (default: %(default)s)")
    parser.add_argument("--binning", type=int, default=1, help="films this many times smaller per axis, against "
                        "the box-averaged references (default: %(default)s)")


def _combined_options(args, weights: str, seconds: float) -> dict:
    return {"weights": weights, "patches": args.patches, "lines": args.lines, "budget": seconds}


def _render(scene, technique: str, seconds: float, seed: int, options: dict):
    from renderer.render import render

    return render(scene, technique=technique, seconds=seconds, seed=seed, progress=False, **options)


def _render_combined(scene, seconds: float, seed: int, options: dict):
    """The combined renderer through :func:`renderer.combined.render_combined`, for its time split."""
    from renderer.combined import render_combined
    from renderer.kernels.data import prepare_scene

    return render_combined(prepare_scene(scene)[0], seconds=seconds, seed=seed, **options)


def _seed_note(args, seed: int) -> str:
    return f" (seed {seed})" if args.seeds > 1 else ""


def _relative_error(values: list[float]) -> float:
    """Standard error of the mean of ``values`` over the mean."""
    return float(np.std(values, ddof=1) / math.sqrt(len(values)) / np.mean(values))


def _time_split(result) -> str:
    return (f"{result.rounds:g} rounds, BDPT {result.bdpt_spp_mean:.2f} spp, {result.iterations} iterations; "
            f"set-up {result.setup_seconds:.1f} s, pilot {result.pilot.seconds:.1f} s, plan {result.plan_seconds:.2f} s, "
            f"main {result.main_seconds:.1f} s (compile {result.compile_seconds:.1f} s apart)")


def _bias(args, name: str, scene, ref, weights: str) -> tuple[float, float]:
    """Cross-term estimate of the squared bias (relMSE units) and the block-mean bias of ``weights``."""
    from renderer.bench.raybundle import cross_block_relmse, cross_relmse

    first, second = (_render_combined(scene, args.bias_seconds, args.seed + 100 + k,
                                      _combined_options(args, weights, args.bias_seconds)).image for k in range(2))
    return cross_relmse(first, second, ref), cross_block_relmse(first, second, ref)


def run(args) -> dict:
    from renderer.bench.raybundle import downsampled
    from renderer.bench.speed import _choose_variant, measure_mitsuba
    from renderer.compare import relmse
    from renderer.scene import builtin

    names = [n.strip() for n in args.scenes.split(",") if n.strip()]
    weightings = [w.strip() for w in args.weights.split(",") if w.strip()]
    for name in names:
        if name not in builtin.NAMES:
            raise ValueError(f"bench combined: unknown scene '{name}'; choose from {', '.join(builtin.NAMES)}")
    for weights in weightings:
        if weights not in ("prefix", "seed"):
            raise ValueError(f"bench combined: --weights takes prefix and seed, got {weights!r}")
    if not weightings:
        raise ValueError("bench combined: --weights names no weighting")
    if args.seeds < 1:
        raise ValueError(f"bench combined: --seeds must be a positive integer, got {args.seeds}")
    if args.binning < 1:
        raise ValueError(f"bench combined: --binning must be a positive integer, got {args.binning}")
    print(f"# NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS', 'default')}, cpus={os.cpu_count()}, "
          f"{args.seconds:g} s per technique and scene; ray bundles {args.patches} patches, "
          f"{'default' if args.lines is None else f'{args.lines}^2'} lines; seeds {args.seed}..{args.seed + args.seeds - 1}",
          flush=True)
    mitsuba = None if args.no_mitsuba or args.binning > 1 else _choose_variant("auto")
    bundle_options = {"patches": args.patches, "lines": args.lines}
    runs: dict[tuple[str, str], list[float]] = {}  # relMSE of each seed's render
    figures: dict = {}
    seeds = range(args.seed, args.seed + args.seeds)
    with tempfile.TemporaryDirectory() as scratch:
        for name in names:
            scene, ref = downsampled(builtin.load_builtin(name), builtin.reference(name), args.binning)
            for seed in seeds:
                for technique in SINGLES:
                    result = _render(scene, technique, args.seconds, seed, bundle_options if technique == "raybundle" else {})
                    runs.setdefault((name, technique), []).append(relmse(result.image, ref))
                    print(f"{name:15s} {technique:16s} {result.spp:5d} spp/iterations in {result.seconds:6.1f} s: "
                          f"relMSE {runs[name, technique][-1]:.4g}{_seed_note(args, seed)}", flush=True)
                for weights in weightings:
                    label = f"combined-{weights}"
                    result = _render_combined(scene, args.seconds, seed, _combined_options(args, weights, args.seconds))
                    runs.setdefault((name, label), []).append(relmse(result.image, ref))
                    if weights == weightings[0]:
                        for part, seconds in (("setup", result.setup_seconds), ("pilot", result.pilot.seconds)):
                            key = f"{name.replace('-', '_')}_{part}_seconds"
                            figures[key] = figures.get(key, 0.0) + seconds / args.seeds
                    print(f"{name:15s} {label:16s} in {result.seconds:6.1f} s: relMSE {runs[name, label][-1]:.4g}; "
                          f"{_time_split(result)}{_seed_note(args, seed)}", flush=True)
            if mitsuba is not None:
                row = measure_mitsuba(name, builtin.scene_path(name), args.seconds, mitsuba, Path(scratch))
                if "mitsuba_relmse" in row:
                    runs[name, "mitsuba"] = [row["mitsuba_relmse"]]
                    print(f"{name:15s} {'mitsuba-path':16s} {row['mitsuba_spp']:5d} spp: relMSE "
                          f"{row['mitsuba_relmse']:.4g} ({row['mitsuba_variant']})", flush=True)
            if args.bias:
                for weights in weightings:
                    squared, block = _bias(args, name, scene, ref, weights)
                    key = f"{name.replace('-', '_')}_{weights}_bias2"
                    figures[key] = squared
                    print(f"{name:15s} combined-{weights:7s} bias: cross-term relMSE {squared:.3g}, "
                          f"block relMSE {block:.3g} ({args.bias_seconds:g} s renders)", flush=True)
    if mitsuba is None:
        print("# Mitsuba 3 not run: the combined_vs_mitsuba ratios are missing")
    setup_figures = {key: figures.pop(key) for key in list(figures) if key.endswith(("_setup_seconds", "_pilot_seconds"))}
    table = {key: float(np.mean(values)) for key, values in runs.items()}
    head = f"combined-{weightings[0]}"
    best = {name: min(("bdpt", "raybundle"), key=lambda single: table[name, single]) for name in names}
    ratios = {name: table[name, head] / table[name, best[name]] for name in names}
    result = {"combined_vs_best_single": max(ratios.values())}
    for name in names:
        scene_key = name.replace("-", "_")
        result[f"{scene_key}_vs_best_single"] = ratios[name]
        if args.seeds > 1:
            error = ratios[name] * math.hypot(_relative_error(runs[name, head]), _relative_error(runs[name, best[name]]))
            result[f"{scene_key}_vs_best_single_se"] = error
            print(f"# {name}: combined-{weightings[0]} / {best[name]} = {ratios[name]:.3f} +- {error:.3f} "
                  f"(means over {args.seeds} seeds)", flush=True)
        for other in ("bdpt", "raybundle", "path", "mitsuba"):
            if (name, other) in table:
                result[f"{scene_key}_vs_{other}"] = table[name, head] / table[name, other]
        for weights in weightings[1:]:
            result[f"{scene_key}_{weights}_vs_{weightings[0]}"] = table[name, f"combined-{weights}"] / table[name, head]
    result.update(figures)
    result.update(setup_figures)
    return result
