"""``renderer figure3 SCENE``: the seed's Figure 3 as one PNG panel.

The combined renderer (:func:`renderer.combined.render_combined`) renders the scene for a
time budget; the panel shows, as the seed's figure does, BDPT, weighted BDPT and the combined
image above, ray bundles and weighted ray bundles below, plus the two weight images (BDPT's
and the ray bundles' share per pixel, black 0, white 1) and, for a built-in scene, Mitsuba's
reference. Radiance tiles share one exposure; every tile is labelled with its relMSE when a
reference is known (the weighted tiles are parts of a sum, so they get none). With the prefix
weights' default ``glossy_first=bdpt`` the ray-bundle tiles lack the light first reflected by
a glossy surface, which is BDPT's alone (docs/combined.md); ``--option glossy_first=bundles``
shows the ray bundles' whole image. The PNG is written atomically.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

import numpy as np

DEFAULT_SCENE = "cornell-glossy"
TILES = (("bdpt", "BDPT"), ("bdpt_weighted", "weighted BDPT"), ("combined", "combined"),
         ("weight_bdpt", "weight of BDPT"), ("raybundle", "ray bundles"),
         ("raybundle_weighted", "weighted ray bundles"), ("reference", "reference (Mitsuba 3)"),
         ("weight_raybundle", "weight of ray bundles"))


def add_command(commands) -> None:
    """Register the ``figure3`` subcommand on the CLI's subparsers."""
    parser = commands.add_parser("figure3", help="the seed's Figure 3: BDPT, ray bundles, weighted, combined, weights",
                                 description=__doc__.splitlines()[0])
    parser.add_argument("scene", nargs="?", default=DEFAULT_SCENE, help="scene.xml or a built-in name (default: %(default)s)")
    parser.add_argument("--time", type=float, default=30.0, metavar="SECONDS", help="render time, pilot included (default: %(default)s)")
    parser.add_argument("--weights", choices=("prefix", "seed"), default="prefix", help="weighting (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default: %(default)s)")
    parser.add_argument("--exposure", type=float, default=0.0, help="exposure in stops (default: %(default)s)")
    parser.add_argument("-o", "--output", help="the PNG (default: figure3-<scene>.png)")
    parser.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                        help="an option of the combined renderer, e.g. --option patches=25000 (repeatable)")
    parser.set_defaults(handler=figure3_command)


def figure3_command(args: argparse.Namespace) -> int:
    from renderer.cli import resolve_scene, scene_label, technique_options
    from renderer.combined import render_combined
    from renderer.kernels.data import prepare_scene
    from renderer.scene import builtin, load_scene

    path = resolve_scene(args.scene)
    output = Path(args.output or f"figure3-{scene_label(path)}.png")
    if output.suffix.lower() != ".png":
        raise ValueError(f"{output}: figure3 writes a .png")
    if not (output.parent if str(output.parent) else Path(".")).is_dir():
        raise ValueError(f"{output}: the folder {output.parent} does not exist")
    options = technique_options(args.option)
    kernel_scene, _ = prepare_scene(load_scene(path))
    result = render_combined(kernel_scene, seconds=args.time, seed=args.seed, weights=args.weights, **options)
    reference = builtin.reference(args.scene) if args.scene in builtin.NAMES and not Path(args.scene).is_file() else None
    write_panel(output, result.images, reference, f"{scene_label(path)}: combined ({args.weights} weights), "
                f"{result.seconds:.0f} s, {result.bdpt_spp_mean:.1f} BDPT spp, {result.iterations} ray-bundle iterations",
                args.exposure)
    print(f"{scene_label(path)}: figure 3 -> {output}")
    print(f"seconds={result.seconds:.4f} rounds={result.rounds} bdpt_spp_mean={result.bdpt_spp_mean:.4g} "
          f"iterations={result.iterations} output={output}")
    return 0


def write_panel(output: str | os.PathLike, images: dict, reference: np.ndarray | None, title: str,
                exposure: float = 0.0) -> Path:
    """Lay the tiles of ``images`` out 4 x 2 with labels and write the PNG atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from renderer.compare import relmse
    from renderer.imageio import linear_to_srgb

    output = Path(output)
    height, width = images["combined"].shape[:2]
    figure, axes = plt.subplots(2, 4, figsize=(4 * 3.2, 2 * (3.2 * height / width + 0.5) + 0.4), squeeze=False)
    scale = 2.0 ** exposure
    for axis, (key, label) in zip(axes.ravel(), TILES):
        axis.set_axis_off()
        if key == "reference" and reference is None:
            continue
        tile = reference if key == "reference" else images[key]
        if tile.ndim == 2:
            axis.imshow(np.clip(tile, 0.0, 1.0), cmap="gray", vmin=0.0, vmax=1.0, interpolation="nearest")
        else:
            axis.imshow(linear_to_srgb(np.clip(tile * scale, 0.0, 1.0)), interpolation="nearest")
            if reference is not None and key in ("bdpt", "raybundle", "combined"):
                label += f"\nrelMSE {relmse(tile, reference):.3g}"
        axis.set_title(label, fontsize=9)
    figure.suptitle(title, fontsize=10)
    figure.tight_layout()
    handle, temp = tempfile.mkstemp(suffix=".png", dir=output.parent if str(output.parent) else ".")
    os.close(handle)
    try:
        figure.savefig(temp, dpi=100)
        os.replace(temp, output)
    finally:
        plt.close(figure)
        if os.path.exists(temp):
            os.unlink(temp)
    return output
