"""Ray-bundle options at equal time: relMSE against the reference, paired by seed.

Each configuration (a JSON object of :class:`renderer.raybundle.RayBundleIteration` options)
renders the scene for ``--seconds`` per seed, set-up included, with the same seeds, so the
configurations are compared run by run: one run's relMSE moves by 10-20% with its seed (the
iteration's noise is low-frequency). Prints one line per configuration, then a final line
``raybundle_options_relmse=<mean relMSE per configuration, in order>``.

    PYTHONPATH=. python examples/raybundle_options.py --configs '[{}, {"patches": 10000}]'
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from renderer.bench.raybundle import cross_relmse
from renderer.compare import relmse
from renderer.kernels.data import prepare_scene
from renderer.raybundle import RayBundleIteration
from renderer.scene.builtin import load_builtin, reference


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="cornell-box", help="built-in scene (default: %(default)s)")
    parser.add_argument("--seconds", type=float, default=30.0, help="seconds per run (default: %(default)s)")
    parser.add_argument("--configs", default="[{}]", help="JSON list of option objects (default: the defaults)")
    parser.add_argument("--seeds", default="1,2", help="comma-separated seeds (default: %(default)s)")
    args = parser.parse_args()
    configs = json.loads(args.configs)
    if not isinstance(configs, list) or not all(isinstance(c, dict) for c in configs):
        raise SystemExit("--configs: expected a JSON list of objects, e.g. '[{}, {\"patches\": 10000}]'")
    seeds = [int(s) for s in args.seeds.split(",")]
    kernel_scene, _ = prepare_scene(load_builtin(args.scene))
    ref = reference(args.scene)
    # compile (or load) every kernel first, so that no run pays for it
    RayBundleIteration(kernel_scene, patches=len(kernel_scene.mesh.triangles), lines=2, eye_spp=1, burn_in=0).step()
    means = []
    for options in configs:
        errors, images, iterations = [], [], []
        for seed in seeds:
            start = time.perf_counter()
            engine = RayBundleIteration(kernel_scene, seed=seed, **options)
            while time.perf_counter() - start < args.seconds:
                engine.iterate(2)
            errors.append(relmse(engine.image, ref))
            images.append(engine.image)
            iterations.append(engine.iterations)
        cross = cross_relmse(images[0], images[1], ref) if len(images) > 1 else float("nan")
        print(f"{json.dumps(options)}: iterations {iterations}, relMSE {', '.join(f'{e:.4g}' for e in errors)}, "
              f"cross term of the first two seeds {cross:.3g}", flush=True)
        means.append(float(np.mean(errors)))
    print("raybundle_options_relmse=" + ",".join(f"{m:.6g}" for m in means))


if __name__ == "__main__":
    main()
