"""The ``renderer`` command line: ``render``, ``info``, ``compare`` and ``bench``.

Where a scene is expected, a file path or the name of a built-in scene
(``cornell-box``, ``cornell-glossy``, ``cornell-caustic``, ``room``) is accepted; where an
image is expected, a built-in scene's name means its Mitsuba reference. Errors in the
input are reported as one line ``renderer: error: ...`` with exit status 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from renderer.scene import SceneError, builtin, load_scene
from renderer.scene.model import BLEND, MATERIAL_NAMES, Scene


def main(argv: list[str] | None = None) -> int:
    """Run the command line with ``argv`` (default: ``sys.argv[1:]``); returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.handler(args)
    except (SceneError, ValueError, OSError) as exc:
        print(f"renderer: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("renderer: interrupted", file=sys.stderr)
        return 130


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of all subcommands."""
    parser = argparse.ArgumentParser(prog="renderer", description="Render Mitsuba 3 XML scenes and compare images.")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    render = commands.add_parser("render", help="render a scene to an image", description="Render a scene (default: the built-in cornell-box).")
    render.add_argument("scene", nargs="?", default=builtin.DEFAULT, help="scene.xml or a built-in scene name (default: %(default)s)")
    render.add_argument("--technique", default="path", help="rendering technique (default: %(default)s); --list-techniques shows them")
    render.add_argument("--list-techniques", action="store_true", help="list the available techniques and exit")
    budget = render.add_mutually_exclusive_group()
    budget.add_argument("--spp", type=int, help="samples per pixel")
    budget.add_argument("--time", type=float, metavar="SECONDS", help="render for this many seconds (after compilation)")
    render.add_argument("--seed", type=int, default=0, help="random seed (default: %(default)s)")
    render.add_argument("-o", "--output", help="output image: .exr, .png or .npy (default: <scene>.exr)")
    render.add_argument("--variance", metavar="PATH", help="also write the variance of each pixel's mean")
    render.add_argument("--exposure", type=float, default=0.0, help="exposure in stops for a .png output (default: 0)")
    render.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    render.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                        help="an option of the technique, e.g. --option patches=25000 (repeatable)")
    render.add_argument("--weights", choices=("prefix", "seed"),
                        help="weighting of --technique combined (default: prefix; docs/combined.md)")
    render.add_argument("--debug-strategies", metavar="DIR",
                        help="bdpt: write the image of every (s, t) strategy, weighted and unweighted, as EXR into DIR")
    render.set_defaults(handler=render_command)

    info = commands.add_parser("info", help="describe a scene: counts, bounds, materials, emitters")
    info.add_argument("scene", help="scene.xml or a built-in scene name")
    info.set_defaults(handler=info_command)

    compare = commands.add_parser("compare", help="relMSE and channel means of image A against reference B")
    compare.add_argument("image", help="image A (.exr, .png, .npy)")
    compare.add_argument("reference", help="reference B, or a built-in scene name for its Mitsuba reference")
    compare.add_argument("-o", "--output", help="write the difference A - B (absolute value for .png)")
    compare.set_defaults(handler=compare_command)

    bench = commands.add_parser("bench", help="run a benchmark part (without PART: list them)", add_help=False)
    bench.add_argument("part", nargs="?", help="the part to run")
    bench.add_argument("part_args", nargs=argparse.REMAINDER, help="options of the part (see: renderer bench PART --help)")
    bench.set_defaults(handler=bench_command)

    from renderer import figure3, report

    figure3.add_command(commands)
    report.add_command(commands)
    return parser


def resolve_scene(name: str) -> Path:
    """A scene file path, or the ``scene.xml`` of a built-in scene of that name."""
    path = Path(name)
    if path.is_file() or name not in builtin.NAMES:
        return path
    return builtin.scene_path(name)


def scene_label(path: Path) -> str:
    """A short name for a scene file: its folder's name for ``scene.xml``, else its stem."""
    return path.parent.name if path.stem == "scene" and path.parent.name else path.stem


def technique_options(pairs: list[str]) -> dict:
    """``["patches=25000", "mode=fast"]`` -> ``{"patches": 25000, "mode": "fast"}`` (numbers parsed)."""
    options = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not key.isidentifier():
            raise ValueError(f"--option: expected KEY=VALUE with an identifier KEY, got {pair!r}")
        for kind in (int, float):
            try:
                options[key] = kind(text)
                break
            except ValueError:
                continue
        else:
            options[key] = text
    return options


def render_command(args: argparse.Namespace) -> int:
    from renderer import render as render_module
    from renderer.imageio import write_image

    if args.list_techniques:
        print("\n".join(render_module.available_techniques()))
        return 0
    render_module.technique_class(args.technique)  # an unknown name fails before any work
    path = resolve_scene(args.scene)
    output = Path(args.output or f"{scene_label(path)}.exr")
    for target in filter(None, (output, args.variance and Path(args.variance))):
        _check_output(target)
    scene = load_scene(path)
    options = technique_options(args.option)
    if args.debug_strategies:
        options["debug_strategies"] = args.debug_strategies
    if args.weights is not None:
        if args.technique != "combined":
            raise ValueError("--weights: only --technique combined has weightings")
        options["weights"] = args.weights
    if args.technique == "combined" and args.time is not None:
        options.setdefault("budget", args.time)  # the pilot takes its share of the time budget
    result = render_module.render(scene, technique=args.technique, spp=args.spp, seconds=args.time, seed=args.seed,
                                  progress=not args.quiet, **options)
    if result.spp == 0:
        print("renderer: interrupted before the first pass ended; nothing written", file=sys.stderr)
        return 130
    write_image(output, result.image, exposure=args.exposure)
    if args.variance:
        write_image(args.variance, result.variance)
    state = "interrupted, image so far" if result.interrupted else "done"
    print(
        f"{scene_label(path)}: {result.technique}, {result.spp} spp in {result.seconds:.2f} s "
        f"({result.samples_per_second / 1e6:.3f} M samples/s; compile {result.compile_seconds:.2f} s, "
        f"BVH {result.bvh_seconds:.2f} s), {state} -> {output}"
    )
    if result.bad_samples:
        print(f"warning: {result.bad_samples} non-finite samples were counted as 0", file=sys.stderr)
    print(f"spp={result.spp} seconds={result.seconds:.4f} samples_per_second={result.samples_per_second:.6g} "
          f"interrupted={int(result.interrupted)} output={output}")
    return 0


def _check_output(path: Path) -> None:
    from renderer.imageio import FORMATS

    if path.suffix.lower() not in FORMATS:
        raise ValueError(f"{path}: unknown image format '{path.suffix}'; use one of {', '.join(FORMATS)}")
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise ValueError(f"{path}: the folder {folder} does not exist")


def info_command(args: argparse.Namespace) -> int:
    path = resolve_scene(args.scene)
    print(describe_scene(load_scene(path)))
    return 0


def describe_scene(scene: Scene) -> str:
    """A human-readable summary: camera, counts, bounds, materials and emitters."""
    mesh, cam, mats = scene.mesh, scene.camera, scene.materials
    low, high = mesh.positions.min(axis=0), mesh.positions.max(axis=0)
    depth = "unbounded" if scene.max_depth == -1 else str(scene.max_depth)
    lines = [
        f"scene      {scene.name}",
        f"camera     {cam.width}x{cam.height}, fov_x {np.degrees(cam.fov_x):.4g} deg, origin {_vec(cam.origin)}, looking along {_vec(cam.direction)}",
        f"integrator path, max_depth {depth}, rr_depth {scene.rr_depth}",
        f"geometry   {len(scene.shape_names)} shapes, {len(mesh.triangles)} triangles, {len(mesh.positions)} vertices",
        f"bounds     {_vec(low)} .. {_vec(high)}",
        f"materials  {len(mats.kind)}",
    ]
    for row, name in enumerate(scene.material_names):
        used = int(np.sum(mesh.material == row))
        lines.append(f"  {row:3d} {name:<24} {_material(mats, row):<52} {used} triangles")
    area = _triangle_areas(mesh)
    lines.append(f"emitters   {len(scene.emitters.radiance)} (one-sided area lights)")
    for index, radiance in enumerate(scene.emitters.radiance):
        mask = mesh.emitter == index
        shape = scene.shape_names[int(mesh.shape[mask][0])] if mask.any() else "-"
        emitter_area = float(area[mask].sum())
        power = np.pi * emitter_area * radiance
        lines.append(f"  {index:3d} {shape:<24} radiance {_vec(radiance)}, area {emitter_area:.4g} m^2, power {_vec(power)} W")
    return "\n".join(lines)


def _material(mats, row: int) -> str:
    kind = int(mats.kind[row])
    text = MATERIAL_NAMES[kind]
    if kind == BLEND:
        first, second = mats.children[row]
        text += f" weight {mats.weight[row]:.4g} of rows {first}, {second}"
    else:
        text += f" {_vec(mats.reflectance[row])}"
        if mats.alpha[row] > 0:
            text += f" alpha {mats.alpha[row]:.4g}"
    return text + (" twosided" if mats.twosided[row] else "")


def _triangle_areas(mesh) -> np.ndarray:
    p = mesh.positions[mesh.triangles]
    return 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)


def _vec(values) -> str:
    return "(" + ", ".join(f"{v:.4g}" for v in values) + ")"


def load_image_or_reference(name: str) -> np.ndarray:
    """An image file, or the Mitsuba reference of the built-in scene of that name."""
    from renderer.imageio import read_image

    if not Path(name).is_file() and name in builtin.NAMES:
        return builtin.reference(name)
    return read_image(name)


def compare_command(args: argparse.Namespace) -> int:
    from renderer.compare import compare, difference
    from renderer.imageio import write_image

    image, reference = load_image_or_reference(args.image), load_image_or_reference(args.reference)
    result = compare(image, reference)
    ratio = result.mean_image / np.where(result.mean_reference != 0, result.mean_reference, np.nan)
    print(f"A          {args.image}  {image.shape[1]}x{image.shape[0]}")
    print(f"B          {args.reference}")
    print(f"relMSE     {result.relmse:.6g}   (mean of (A - B)^2 / (B^2 + 0.01))")
    print(f"mean A     {_vec(result.mean_image)}")
    print(f"mean B     {_vec(result.mean_reference)}")
    print(f"A / B      {_vec(ratio)}")
    print(f"max |A-B|  {result.max_abs_difference:.6g}")
    if args.output:
        diff = difference(image, reference)
        write_image(args.output, np.abs(diff) if Path(args.output).suffix.lower() == ".png" else diff)
        print(f"difference -> {args.output}")
    print(result.summary())
    return 0


def bench_command(args: argparse.Namespace) -> int:
    from renderer import bench

    if args.part in (None, "-h", "--help"):
        print("usage: renderer bench PART [options]   (renderer bench PART --help for a part's options)\nparts:")
        for name, part in sorted(bench.parts().items()):
            print(f"  {name:<12} {part.description}")
        return 0
    bench.run_part(args.part, args.part_args)
    return 0
