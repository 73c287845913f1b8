"""Speed of the renderer's foundation, beside Mitsuba 3 when it is installed.

For each of the four shipped scenes and one generated scene of at least a million
triangles (a finely tessellated sphere in the Cornell box, written as binary PLY):

* BVH build time (``prepare_scene``'s measure, compile excluded by a warm-up build);
* closest-hit rays per second on incoherent rays (uniform origins in the scene's bounds,
  uniform directions), one ray at a time and in packets of four (``renderer.kernels.packet``);
* path-traced samples per second over a fixed time budget at the scene's own max depth,
  and the relMSE of that image against the Mitsuba reference (shipped scenes only);
* start-up: a fresh process that loads the scene and renders one sample per pixel, with
  an empty ``NUMBA_CACHE_DIR`` (cold, once: compilation does not depend on the scene) and
  with a warm one (each scene).

With Mitsuba 3 importable, each scene is rendered by Mitsuba's ``path`` integrator for the
same budget, and the ratios ours/Mitsuba of samples per second and of relMSE at equal
time are printed. The two renderers take turns, ``--rounds`` times per scene (ours, then
Mitsuba, then ours again, ...): on a shared machine the load drifts within seconds, and a
scene's speed ratio is the median of its rounds' ratios, each from two renders a few
seconds apart (the rounds' ratios are printed too). Samples per second are medians over
the rounds; relMSE and its ratio come from the first round. Final line:
``pt_speed_ratio=<min over scenes of the median ours/Mitsuba samples per second>``
(``nan`` without Mitsuba).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from renderer.bench import _mitsuba

DESCRIPTION = "BVH build, closest-hit rays/s, path-traced samples/s, cold/warm start-up; Mitsuba 3 side by side"
GENERATED = "sphere-1m"


def add_arguments(parser) -> None:
    parser.add_argument("--seconds", type=float, default=8.0,
                        help="render budget per scene, renderer and round (default: %(default)s)")
    parser.add_argument("--rounds", type=int, default=3,
                        help="turns of ours and Mitsuba per scene; the ratio is their median (default: %(default)s)")
    parser.add_argument("--scenes", default="cornell-box,cornell-glossy,cornell-caustic,room," + GENERATED,
                        help="comma-separated built-in scenes and/or 'sphere-1m' (default: all five)")
    parser.add_argument("--triangles", type=int, default=1_000_000, help="size of the generated scene (default: %(default)s)")
    parser.add_argument("--rays", type=int, default=1 << 20, help="rays for the closest-hit measure (default: %(default)s)")
    parser.add_argument("--no-mitsuba", action="store_true", help="do not run Mitsuba 3 even when installed")
    parser.add_argument("--no-startup", action="store_true", help="skip the start-up measures (child processes)")
    parser.add_argument("--variant", default="auto", choices=("auto", "llvm_ad_rgb", "scalar_rgb"),
                        help="Mitsuba variant (auto: llvm_ad_rgb if a libLLVM >= 16 is found, else scalar_rgb)")


def run(args) -> dict:
    from renderer.scene.builtin import NAMES, scene_path

    names = [name.strip() for name in args.scenes.split(",") if name.strip()]
    for name in names:
        if name not in NAMES and name != GENERATED:
            raise ValueError(f"bench speed: unknown scene '{name}'; choose from {', '.join(NAMES)}, {GENERATED}")
    if args.rounds < 1:
        raise ValueError(f"bench speed: --rounds must be at least 1, got {args.rounds}")
    mitsuba = None if args.no_mitsuba else _choose_variant(args.variant)
    print(f"# NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS', 'default')}, cpus={os.cpu_count()}, "
          f"render budget {args.seconds:g} s per scene, renderer and round, {args.rounds} rounds")
    with tempfile.TemporaryDirectory(prefix="renderer-bench-") as scratch:
        scratch = Path(scratch)
        paths = {name: (generate_sphere_scene(scratch / GENERATED, args.triangles) if name == GENERATED else scene_path(name))
                 for name in names}
        if not args.no_startup:
            cold = startup_seconds(paths[names[0]], scratch / "numba-cache")
            print(f"cold start-up ({names[0]}, empty numba cache): {cold['wall']:.2f} s wall, "
                  f"compile {cold['compile']:.2f} s")
        rows = []
        for name in names:
            row, kernel_scene = measure_rays(name, paths[name], args.rays)
            if not args.no_startup:
                row["warm_start"] = startup_seconds(paths[name], scratch / "numba-cache")["wall"]
            rounds = []
            for _ in range(args.rounds):
                measured = measure_ours(name, kernel_scene, args.seconds)
                if mitsuba is not None:
                    measured.update(measure_mitsuba(name, paths[name], args.seconds, mitsuba, scratch))
                rounds.append(measured)
            row.update(_over_rounds(rounds))
            rows.append(row)
            print(_row_text(row), flush=True)
    print(_table(rows))
    ratios = [row["speed_ratio"] for row in rows if "speed_ratio" in row]
    if mitsuba is None:
        print("# Mitsuba 3 not run (not installed, or --no-mitsuba): pt_speed_ratio is nan")
    return {"pt_speed_ratio": min(ratios) if ratios else math.nan}


def _choose_variant(requested: str) -> dict | None:
    """The Mitsuba variant to use and its libLLVM, or None when Mitsuba is not installed."""
    if not _mitsuba.mitsuba_installed():
        print("# mitsuba is not importable (pip install '.[bench]'): running without it")
        return None
    libllvm = _mitsuba.find_libllvm()
    if requested == "scalar_rgb" or (requested == "auto" and libllvm is None):
        print("# Mitsuba variant scalar_rgb (no libLLVM >= 16 found for llvm_ad_rgb): not the issue's anchor")
        return {"variant": "scalar_rgb", "libllvm": None}
    print(f"# Mitsuba variant llvm_ad_rgb with DRJIT_LIBLLVM_PATH={libllvm}")
    return {"variant": "llvm_ad_rgb", "libllvm": libllvm}


def generate_sphere_scene(folder: Path, triangles: int) -> Path:
    """The Cornell box without its boxes, holding a diffuse sphere of >= ``triangles`` triangles."""
    from renderer.scene.builtin import scene_path

    folder.mkdir(parents=True, exist_ok=True)
    positions, faces = tessellated_sphere(triangles)
    write_binary_ply(folder / "sphere.ply", positions, positions, faces)
    box = scene_path("cornell-box").read_text()
    shape = """    <shape type="ply" id="sphere">
        <string name="filename" value="sphere.ply"/>
        <transform name="to_world">
            <scale value="0.5"/>
            <translate x="0" y="-0.45" z="0"/>
        </transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.75, 0.75, 0.75"/></bsdf>
    </shape>
</scene>
"""
    (folder / "scene.xml").write_text(box[: box.index("    <!-- boxes -->")] + shape)
    return folder / "scene.xml"


def tessellated_sphere(triangles: int) -> tuple[np.ndarray, np.ndarray]:
    """A unit latitude-longitude sphere of at least ``triangles`` CCW triangles (no degenerate ones)."""
    n_phi = int(math.ceil(math.sqrt(triangles)))
    n_theta = int(math.ceil(triangles / (2 * n_phi))) + 1
    theta = np.linspace(0.0, np.pi, n_theta + 1)[1:-1, None]
    phi = np.linspace(0.0, 2.0 * np.pi, n_phi, endpoint=False)[None, :]
    rings = np.stack(np.broadcast_arrays(np.sin(theta) * np.cos(phi), np.cos(theta), np.sin(theta) * np.sin(phi)), axis=-1)
    positions = np.concatenate([[[0.0, 1.0, 0.0]], rings.reshape(-1, 3), [[0.0, -1.0, 0.0]]])
    index = np.empty((n_theta + 1, n_phi), dtype=np.int64)  # vertex of ring j, column i; one vertex per pole
    index[0], index[-1] = 0, len(positions) - 1
    index[1:-1] = 1 + np.arange((n_theta - 1) * n_phi).reshape(n_theta - 1, n_phi)
    a, d = index[:-1], np.roll(index[:-1], -1, axis=1)  # ring j: columns i and i + 1
    b, c = index[1:], np.roll(index[1:], -1, axis=1)  # ring j + 1
    lower = np.stack([a, c, b], axis=-1)[:-1]  # degenerate on the last ring (b, c at the pole)
    upper = np.stack([a, d, c], axis=-1)[1:]  # degenerate on the first ring (a, d at the pole)
    faces = np.concatenate([lower.reshape(-1, 3), upper.reshape(-1, 3)]).astype(np.int32)
    return positions, faces


def write_binary_ply(path: Path, positions: np.ndarray, normals: np.ndarray, faces: np.ndarray) -> None:
    """A little-endian binary PLY with float positions and normals and triangle faces."""
    header = (
        f"ply\nformat binary_little_endian 1.0\nelement vertex {len(positions)}\n"
        + "".join(f"property float {name}\n" for name in ("x", "y", "z", "nx", "ny", "nz"))
        + f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode("ascii")
    vertices = np.concatenate([positions, normals], axis=1).astype("<f4")
    records = np.empty(len(faces), dtype=[("n", "u1"), ("v", "<i4", (3,))])
    records["n"], records["v"] = 3, faces
    path.write_bytes(header + vertices.tobytes() + records.tobytes())


def measure_rays(name: str, path: Path, n_rays: int) -> tuple[dict, object]:
    """Load time, BVH build and closest-hit rays/s of our renderer; also the prepared scene."""
    from renderer.bench._rays import random_rays, trace_closest, trace_closest_packets
    from renderer.kernels.data import prepare_scene
    from renderer.scene import load_scene

    start = time.perf_counter()
    scene = load_scene(path)
    load_seconds = time.perf_counter() - start
    _warm_up_bvh()
    kernel_scene, bvh_seconds = prepare_scene(scene)

    low, high = scene.mesh.positions.min(axis=0), scene.mesh.positions.max(axis=0)
    origins, directions = random_rays(low, high, n_rays, seed=1)
    out_tri, out_t = np.empty(n_rays, dtype=np.int32), np.empty(n_rays)
    trace_closest(kernel_scene.bvh, origins[:64], directions[:64], out_tri[:64], out_t[:64])  # compile
    start = time.perf_counter()
    trace_closest(kernel_scene.bvh, origins, directions, out_tri, out_t)
    rays_per_second = n_rays / (time.perf_counter() - start)
    packet_tri, packet_t = np.empty_like(out_tri), np.empty_like(out_t)
    trace_closest_packets(kernel_scene.bvh, origins[:64], directions[:64], packet_tri[:64], packet_t[:64])  # compile
    start = time.perf_counter()
    trace_closest_packets(kernel_scene.bvh, origins, directions, packet_tri, packet_t)
    packet_rays_per_second = n_rays / (time.perf_counter() - start)
    # the same hits, but for rays that meet two triangles within rounding of the same distance
    if not np.allclose(packet_t, out_t, rtol=1e-12, atol=0.0):
        raise RuntimeError(f"bench speed: {name}: packet and single-ray closest hits differ")

    row = {"scene": name, "triangles": len(scene.mesh.triangles), "load": load_seconds, "bvh": bvh_seconds,
           "rays_per_second": rays_per_second, "packet_rays_per_second": packet_rays_per_second,
           "hit_fraction": float(np.mean(out_tri >= 0))}
    return row, kernel_scene


def measure_ours(name: str, kernel_scene, seconds: float) -> dict:
    """Path-traced samples/s for a time budget, and the image's relMSE (shipped scenes)."""
    from renderer.compare import relmse
    from renderer.render import render
    from renderer.scene.builtin import NAMES, reference

    result = render(kernel_scene, technique="path", seconds=seconds, progress=False)
    row = {"spp": result.spp, "samples_per_second": result.samples_per_second}
    if name in NAMES:
        row["relmse"] = relmse(result.image, reference(name))
    return row


def _over_rounds(rounds: list[dict]) -> dict:
    """One scene's figures from its rounds: rates and the speed ratio as medians, relMSE from the first."""
    row = dict(rounds[0])
    row["samples_per_second"] = float(np.median([r["samples_per_second"] for r in rounds]))
    if all("mitsuba_samples_per_second" in r for r in rounds):
        ratios = [r["samples_per_second"] / r["mitsuba_samples_per_second"] for r in rounds]
        row["mitsuba_samples_per_second"] = float(np.median([r["mitsuba_samples_per_second"] for r in rounds]))
        row["speed_ratio"] = float(np.median(ratios))
        row["speed_ratio_rounds"] = ",".join(f"{ratio:.3f}" for ratio in ratios)
    else:
        row.pop("mitsuba_samples_per_second", None)
    return row


def _warm_up_bvh() -> None:
    from renderer.kernels.bvh import build_bvh
    from renderer.scene.shapes import cube

    box = cube()
    build_bvh(box.positions, box.triangles)


def measure_mitsuba(name: str, path: Path, seconds: float, mitsuba: dict, scratch: Path) -> dict:
    """Mitsuba's samples/s and relMSE for the same budget, and the ratios ours/Mitsuba."""
    from renderer.compare import relmse
    from renderer.scene.builtin import NAMES, reference

    image_path = scratch / f"mitsuba-{name}.npy"
    try:
        report = _mitsuba.render_for(str(path), seconds, mitsuba["variant"], str(image_path), mitsuba["libllvm"], timeout=120 + 4 * seconds)
    except (RuntimeError, subprocess.TimeoutExpired) as exc:
        print(f"# {name}: {exc}")
        return {}
    image = np.load(image_path)
    width_height = image.shape[0] * image.shape[1]
    row = {"mitsuba_spp": report["spp"], "mitsuba_samples_per_second": report["spp"] * width_height / report["seconds"],
           "mitsuba_startup": report["startup_seconds"], "mitsuba_variant": mitsuba["variant"]}
    if name in NAMES:
        row["mitsuba_relmse"] = relmse(image, reference(name))
    return row


def startup_seconds(path: Path, cache_dir: Path) -> dict:
    """Wall seconds of a new process that loads ``path`` and renders 1 spp, with ``cache_dir`` as numba cache."""
    code = (
        "import json, sys\n"
        "from renderer.render import render\n"
        "from renderer.scene import load_scene\n"
        "result = render(load_scene(sys.argv[1]), spp=1, progress=False)\n"
        "print(json.dumps({'compile': result.compile_seconds}))\n"
    )
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir))
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", code, str(path)], env=env, capture_output=True, text=True, timeout=600)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(f"start-up run failed: {done.stderr.strip().splitlines()[-1:]}")
    return {"wall": wall, **json.loads(done.stdout.strip().splitlines()[-1])}


def _with_ratios(row: dict) -> dict:
    if "mitsuba_relmse" in row and "relmse" in row:
        row["relmse_ratio"] = row["relmse"] / row["mitsuba_relmse"]
    return row


def _row_text(row: dict) -> str:
    _with_ratios(row)
    return "# " + " ".join(f"{key}={value:.4g}" if isinstance(value, float) else f"{key}={value}" for key, value in row.items())


def _table(rows: list[dict]) -> str:
    columns = [("scene", "scene", "{}"), ("triangles", "tris", "{}"), ("bvh", "BVH s", "{:.3g}"),
               ("rays_per_second", "Mrays/s", "{:.3g}"), ("packet_rays_per_second", "packet Mrays/s", "{:.3g}"),
               ("samples_per_second", "Msamp/s", "{:.3g}"),
               ("mitsuba_samples_per_second", "Mi Msamp/s", "{:.3g}"), ("speed_ratio", "ours/Mi", "{:.3g}"),
               ("relmse", "relMSE", "{:.3g}"), ("mitsuba_relmse", "Mi relMSE", "{:.3g}"),
               ("relmse_ratio", "relMSE ours/Mi", "{:.3g}"), ("warm_start", "warm start s", "{:.2f}")]
    scale = {"rays_per_second": 1e-6, "packet_rays_per_second": 1e-6, "samples_per_second": 1e-6, "mitsuba_samples_per_second": 1e-6}
    cells = [[title for _, title, _ in columns]]
    for row in rows:
        cells.append([fmt.format(row[key] * scale.get(key, 1)) if key in row else "-" for key, _, fmt in columns])
    widths = [max(len(line[i]) for line in cells) for i in range(len(columns))]
    return "\n".join("  ".join(cell.rjust(width) for cell, width in zip(line, widths)) for line in cells)
