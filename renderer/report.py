"""``renderer report``: every technique on every public scene at equal time, as one HTML page.

For each scene and technique (path, bdpt, raybundle, and the combined renderer with each
weighting) the report renders at ``--seconds`` and at a few shorter budgets (``--fractions``
of it), and writes into ``--output``:

* ``<scene>-<technique>.png``: the image at the full budget (sRGB, ``--exposure``);
* ``<scene>-<technique>-difference.png``: ``|image - reference|`` per pixel (RGB mean), scaled
  by the reference's mean, in a false-colour map;
* ``<scene>-convergence.png``: relMSE against seconds, log-log, one line per technique;
* ``index.html``: the images, the difference images and a table of relMSE, seconds and
  samples per scene; ``report.json``: the same figures.

Every file is written atomically. The last line printed is ``key=value`` per scene and
technique: the relMSE at the full budget.
"""

from __future__ import annotations

import argparse
import html
import json
import os
import tempfile
from pathlib import Path

import numpy as np

TECHNIQUES = ("path", "bdpt", "raybundle", "combined-prefix", "combined-seed")


def add_command(commands) -> None:
    """Register the ``report`` subcommand on the CLI's subparsers."""
    parser = commands.add_parser("report", help="every technique on every public scene at equal time: an HTML page",
                                 description=__doc__.splitlines()[0])
    parser.add_argument("--output", default="report", help="folder of the report, created if missing (default: %(default)s)")
    parser.add_argument("--seconds", type=float, default=8.0, help="full equal-time budget (default: %(default)s; 30 for the issue's figures)")
    parser.add_argument("--fractions", default="0.25,0.5", help="shorter budgets for the convergence plot, as fractions (default: %(default)s)")
    parser.add_argument("--scenes", default="cornell-box,cornell-glossy,cornell-caustic,room", help="built-in scenes (default: %(default)s)")
    parser.add_argument("--techniques", default=",".join(TECHNIQUES), help="techniques (default: %(default)s)")
    parser.add_argument("--patches", type=int, default=10_000, help="ray-bundle patches (default: %(default)s)")
    parser.add_argument("--lines", type=int, default=256, help="ray-bundle lines per axis (default: %(default)s)")
    parser.add_argument("--exposure", type=float, default=0.0, help="exposure of the PNGs in stops (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default: %(default)s)")
    parser.set_defaults(handler=report_command)


def _technique_and_options(label: str, args, seconds: float) -> tuple[str, dict]:
    bundles = {"patches": args.patches, "lines": args.lines}
    if label.startswith("combined-"):
        return "combined", {**bundles, "weights": label.split("-", 1)[1], "budget": seconds}
    return label, bundles if label == "raybundle" else {}


def _check(args) -> tuple[list[str], list[str], list[float]]:
    from renderer.scene import builtin

    scenes = [s.strip() for s in args.scenes.split(",") if s.strip()]
    techniques = [t.strip() for t in args.techniques.split(",") if t.strip()]
    for name in scenes:
        if name not in builtin.NAMES:
            raise ValueError(f"report: unknown scene '{name}'; choose from {', '.join(builtin.NAMES)}")
    for label in techniques:
        if label not in TECHNIQUES:
            raise ValueError(f"report: unknown technique '{label}'; choose from {', '.join(TECHNIQUES)}")
    if not args.seconds > 0:
        raise ValueError(f"report: --seconds must be positive, got {args.seconds}")
    fractions = sorted({float(f) for f in args.fractions.split(",") if f.strip()} | {1.0})
    if any(not 0 < f <= 1 for f in fractions):
        raise ValueError(f"report: --fractions must lie in (0, 1], got {args.fractions}")
    if not scenes or not techniques:
        raise ValueError("report: no scene or no technique to report")
    return scenes, techniques, fractions


def report_command(args: argparse.Namespace) -> int:
    from renderer.compare import relmse
    from renderer.imageio import write_image
    from renderer.render import render
    from renderer.scene import builtin

    scenes, techniques, fractions = _check(args)
    folder = Path(args.output)
    folder.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in scenes:
        scene, reference = builtin.load_builtin(name), builtin.reference(name)
        curves = {}
        for label in techniques:
            points = []
            for fraction in fractions:
                seconds = fraction * args.seconds
                technique, options = _technique_and_options(label, args, seconds)
                result = render(scene, technique=technique, seconds=seconds, seed=args.seed, progress=False, **options)
                error = relmse(result.image, reference)
                points.append((result.seconds, error))
                print(f"{name:15s} {label:16s} budget {seconds:6.1f} s: {result.seconds:6.1f} s, {result.spp} spp/"
                      f"iterations/rounds, relMSE {error:.4g}", flush=True)
            curves[label] = points
            write_image(folder / f"{name}-{label}.png", result.image, exposure=args.exposure)
            write_image(folder / f"{name}-{label}-difference.png", difference_image(result.image, reference))
            rows.append({"scene": name, "technique": label, "relmse": error, "seconds": result.seconds,
                         "samples": result.spp, "budget": args.seconds})
        write_image(folder / f"{name}-reference.png", reference, exposure=args.exposure)
        plot_convergence(folder / f"{name}-convergence.png", name, curves)
    _atomic_text(folder / "report.json", json.dumps(rows, indent=1))
    _atomic_text(folder / "index.html", page(rows, scenes, techniques, args.seconds))
    print(f"report -> {folder / 'index.html'}")
    print(" ".join(f"{r['scene'].replace('-', '_')}_{r['technique'].replace('-', '_')}={r['relmse']:.6g}" for r in rows))
    return 0


def difference_image(image: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """``|image - reference|`` (RGB mean) over the reference's mean, coloured (inferno), as linear RGB.

    The colours are decoded from sRGB, so that the PNG writer's encoding gives the colour map back.
    """
    from matplotlib import colormaps

    from renderer.imageio import srgb_to_linear

    error = np.abs(np.asarray(image) - reference).mean(axis=2) / max(float(reference.mean()), 1e-12)
    return srgb_to_linear(colormaps["inferno"](np.clip(error, 0.0, 1.0))[..., :3])


def plot_convergence(path: Path, name: str, curves: dict) -> None:
    """relMSE against seconds, log-log, one line per technique; written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(5.0, 3.6))
    for label, points in curves.items():
        seconds, errors = zip(*points)
        axis.loglog(seconds, errors, marker="o", label=label)
    axis.set_xlabel("seconds")
    axis.set_ylabel("relMSE")
    axis.set_title(name)
    axis.grid(True, which="both", alpha=0.3)
    axis.legend(fontsize=8)
    figure.tight_layout()
    _atomic(path, lambda temp: figure.savefig(temp, dpi=100, format="png"))
    plt.close(figure)


def page(rows: list[dict], scenes: list[str], techniques: list[str], seconds: float) -> str:
    """The HTML page: per scene a table, the images, the difference images and the convergence plot."""
    parts = ["<!doctype html><html><head><meta charset='utf-8'><title>misseries report</title>",
             "<style>body{font-family:sans-serif} img{width:256px;margin:2px} td,th{padding:2px 8px}"
             "table{border-collapse:collapse} th{border-bottom:1px solid #888}</style></head><body>",
             f"<h1>Every technique on every scene at {seconds:g} s</h1>",
             "<p>relMSE = mean of (x - ref)^2 / (ref^2 + 0.01) against Mitsuba 3's reference. Difference images: "
             "|x - ref| over the reference's mean (inferno, 0 to 1).</p>"]
    for name in scenes:
        quote = html.escape
        parts.append(f"<h2>{quote(name)}</h2><table><tr><th>technique</th><th>relMSE</th><th>seconds</th>"
                     "<th>spp / iterations / rounds</th></tr>")
        for row in (r for r in rows if r["scene"] == name):
            parts.append(f"<tr><td>{quote(row['technique'])}</td><td>{row['relmse']:.4g}</td>"
                         f"<td>{row['seconds']:.1f}</td><td>{row['samples']}</td></tr>")
        parts.append("</table><p>")
        parts.append(f"<figure style='display:inline-block'><img src='{quote(name)}-reference.png'>"
                     "<figcaption>reference</figcaption></figure>")
        for label in techniques:
            parts.append(f"<figure style='display:inline-block'><img src='{quote(name)}-{quote(label)}.png'>"
                         f"<figcaption>{quote(label)}</figcaption></figure>")
        parts.append("</p><p>")
        for label in techniques:
            parts.append(f"<figure style='display:inline-block'><img src='{quote(name)}-{quote(label)}-difference.png'>"
                         f"<figcaption>{quote(label)} difference</figcaption></figure>")
        parts.append(f"</p><p><img style='width:500px' src='{quote(name)}-convergence.png'></p>")
    parts.append("</body></html>")
    return "\n".join(parts)


def _atomic(path: Path, write) -> None:
    handle, temp = tempfile.mkstemp(suffix=path.suffix, dir=path.parent)
    os.close(handle)
    try:
        write(temp)
        os.replace(temp, path)
    finally:
        if os.path.exists(temp):
            os.unlink(temp)


def _atomic_text(path: Path, text: str) -> None:
    _atomic(path, lambda temp: Path(temp).write_text(text))
