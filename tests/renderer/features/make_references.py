"""Render the Mitsuba 3 references of the feature scenes (needs the ``bench`` extra: mitsuba).

    python tests/renderer/features/make_references.py [SPP]

Each scene folder gets ``reference.npy`` (float32 [H, W, 3], the mean of two halves of
``SPP / 2`` samples per pixel with seeds 1 and 2) and ``meta.json`` with the two halves'
relMSE, from which the reference test takes the reference's own noise. ``scalar_rgb`` is
used so that no libLLVM is needed; it renders the same images as ``llvm_ad_rgb``.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent
SCENES = ("transforms", "camera-and-emitters", "mirrored-meshes")


def main(spp: int = 4096) -> None:
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    for name in SCENES:
        scene = mi.load_file(str(HERE / name / "scene.xml"))
        start = time.time()
        halves = [np.array(mi.render(scene, spp=spp // 2, seed=seed), dtype=np.float64) for seed in (1, 2)]
        ref = 0.5 * (halves[0] + halves[1])
        two_half = float(np.mean((halves[0] - halves[1]) ** 2 / (ref**2 + 0.01)))
        np.save(HERE / name / "reference.npy", ref.astype(np.float32))
        meta = {"scene": name, "mitsuba_version": mi.__version__, "variant": "scalar_rgb", "spp": spp,
                "seeds": "half A seed 1, half B seed 2, spp / 2 each", "seconds": round(time.time() - start, 1),
                "two_half_relmse": two_half, "estimated_reference_relmse": two_half / 4.0,
                "layout": "reference.npy: float32 [H, W, 3] linear RGB, row 0 = top of image, column 0 = left"}
        (HERE / name / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
        print(f"{name}: {meta['seconds']} s, two-half relMSE {two_half:.3g}", flush=True)


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:]))
