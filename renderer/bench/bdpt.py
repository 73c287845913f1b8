"""BDPT against the path tracer at equal time on the four public scenes.

Each scene is rendered by ``bdpt`` and by ``path`` for the same ``--seconds`` of rendering
time (compilation and the BVH excluded: both are timed apart by :func:`renderer.render.render`)
with each of ``--seeds`` seeds; the relMSE against the Mitsuba reference is taken per render
and its median over the seeds per technique. A render ends after the pass that reaches the
budget (at least one sample per pixel), so it may run a little longer; each relMSE is
therefore scaled to the budget by ``relMSE * seconds_used / seconds`` (Monte Carlo error
falls as 1 / time; both techniques are unbiased), and the raw figures are printed beside it.
The ratio BDPT / path below 1 means BDPT wins. Both techniques run interleaved in one
process, so they share the machine's load.

Final line: ``bdpt_vs_path_caustic=<median relMSE of BDPT / median relMSE of path on
cornell-caustic>`` (``nan`` when that scene is not among ``--scenes``).
"""

from __future__ import annotations

import os

import numpy as np

DESCRIPTION = "equal-time relMSE of BDPT and the path tracer on the public scenes (median of seeds)"
CAUSTIC = "cornell-caustic"
TECHNIQUES = ("bdpt", "path")


def add_arguments(parser) -> None:
    parser.add_argument("--seconds", type=float, default=20.0,
                        help="rendering time per scene, technique and seed (default: %(default)s)")
    parser.add_argument("--seeds", type=int, default=3, help="seeds per scene and technique (default: %(default)s)")
    parser.add_argument("--scenes", default="cornell-box,cornell-glossy,cornell-caustic,room",
                        help="comma-separated built-in scenes (default: all four)")


def equal_time(name: str, seconds: float, seeds: int) -> dict:
    """Median relMSE over the seeds (and mean spp and seconds) of bdpt and path on scene ``name``."""
    from renderer.compare import relmse
    from renderer.render import render
    from renderer.scene.builtin import load_builtin, reference

    scene = load_builtin(name)
    ref = reference(name)
    runs = {technique: [] for technique in TECHNIQUES}
    for seed in range(seeds):  # interleaved, so that a change in the machine's load hits both
        for technique in TECHNIQUES:
            result = render(scene, technique=technique, seconds=seconds, seed=seed, progress=False)
            error = relmse(result.image, ref)
            runs[technique].append((error, error * result.seconds / seconds, result.spp, result.seconds))
    row = {"scene": name}
    for technique, values in runs.items():
        errors, at_budget, spp, used = zip(*values)
        row[technique] = {"relmse": float(np.median(at_budget)), "raw": float(np.median(errors)),
                          "spp": float(np.mean(spp)), "seconds": float(np.mean(used))}
    row["ratio"] = row["bdpt"]["relmse"] / row["path"]["relmse"]
    return row


def run(args) -> dict:
    from renderer.scene.builtin import NAMES

    names = [name.strip() for name in args.scenes.split(",") if name.strip()]
    for name in names:
        if name not in NAMES:
            raise ValueError(f"bench bdpt: unknown scene '{name}'; choose from {', '.join(NAMES)}")
    if not args.seconds > 0 or args.seeds < 1:
        raise ValueError("bench bdpt: --seconds must be positive and --seeds at least 1")
    print(f"# NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS', 'default')}, cpus={os.cpu_count()}, "
          f"{args.seconds:g} s per render, median of {args.seeds} seeds")
    print(f"{'scene':<16} {'bdpt relMSE':>12} {'raw':>10} {'spp':>6} {'s':>6} {'path relMSE':>12} {'raw':>10} "
          f"{'spp':>6} {'s':>6} {'bdpt/path':>10}")
    ratio_caustic = float("nan")
    for name in names:
        row = equal_time(name, args.seconds, args.seeds)
        b, p = row["bdpt"], row["path"]
        print(f"{name:<16} {b['relmse']:>12.5g} {b['raw']:>10.4g} {b['spp']:>6.1f} {b['seconds']:>6.2f} "
              f"{p['relmse']:>12.5g} {p['raw']:>10.4g} {p['spp']:>6.1f} {p['seconds']:>6.2f} {row['ratio']:>10.4g}",
              flush=True)
        if name == CAUSTIC:
            ratio_caustic = row["ratio"]
    return {"bdpt_vs_path_caustic": ratio_caustic}
