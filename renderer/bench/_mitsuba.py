"""Mitsuba 3 side by side: find a usable variant, render a scene for a time budget.

Mitsuba runs in a child process (``python -m renderer.bench._mitsuba``): its thread pool
and JIT then never share a process with numba's, and a crash of its LLVM back end (libLLVM
16 aborts on some kernels of Mitsuba 3.9.1) cannot end the benchmark. The child prints
one JSON line: samples per pixel, render seconds, start-up seconds; the image goes to an
``.npy`` file.

``llvm_ad_rgb`` needs a system libLLVM >= 16, named by ``DRJIT_LIBLLVM_PATH``; when that
variable is unset the newest ``libLLVM`` found in the usual folders is used. Without one,
``scalar_rgb`` is used instead and the benchmark says so.
"""

from __future__ import annotations

import argparse
import glob
import importlib.util
import json
import os
import re
import subprocess
import sys
import time

import numpy as np

LLVM_FOLDERS = ("/usr/lib/x86_64-linux-gnu", "/usr/lib/aarch64-linux-gnu", "/usr/lib", "/usr/local/lib", "/usr/lib/llvm-*/lib")
MIN_LLVM = 16


def find_libllvm() -> str | None:
    """``DRJIT_LIBLLVM_PATH`` if set, else the newest libLLVM >= 16 in the usual folders."""
    if os.environ.get("DRJIT_LIBLLVM_PATH"):
        return os.environ["DRJIT_LIBLLVM_PATH"]
    found = []
    for folder in LLVM_FOLDERS:
        for path in glob.glob(os.path.join(folder, "libLLVM*.so*")):
            match = re.search(r"libLLVM(?:-|\.so\.)(\d+)", os.path.basename(path))
            if match and int(match.group(1)) >= MIN_LLVM:
                found.append((int(match.group(1)), path))
    return max(found)[1] if found else None


def mitsuba_installed() -> bool:
    """Whether the ``mitsuba`` package can be imported (the ``bench`` extra)."""
    return importlib.util.find_spec("mitsuba") is not None


def render_for(scene_path: str, seconds: float, variant: str, image_path: str, libllvm: str | None, timeout: float) -> dict:
    """Render ``scene_path`` with Mitsuba for ``seconds`` in a child process; its JSON report.

    Raises ``RuntimeError`` with the child's last output when it fails.
    """
    env = dict(os.environ)
    if libllvm:
        env["DRJIT_LIBLLVM_PATH"] = libllvm
    command = [sys.executable, "-m", __name__, scene_path, str(seconds), variant, image_path]
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=timeout)
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    if done.returncode != 0 or not lines:
        tail = (done.stdout + done.stderr).strip().splitlines()[-3:]
        raise RuntimeError(f"Mitsuba ({variant}) exited with status {done.returncode}: {' | '.join(tail)}")
    return json.loads(lines[-1])


def _child(scene_path: str, seconds: float, variant: str, image_path: str) -> None:
    start = time.perf_counter()
    import mitsuba as mi

    mi.set_variant(variant)
    scene = mi.load_file(scene_path)
    np.asarray(mi.render(scene, spp=1, seed=0))  # JIT compile and first image
    startup = time.perf_counter() - start
    total, spp, pass_spp, seed = None, 0, 4, 1
    begin = time.perf_counter()
    while True:
        pass_start = time.perf_counter()
        image = np.asarray(mi.render(scene, spp=pass_spp, seed=seed), dtype=np.float64)[..., :3]
        total = image * pass_spp if total is None else total + image * pass_spp
        spp, seed = spp + pass_spp, seed + 1
        elapsed = time.perf_counter() - begin
        remaining = seconds - elapsed
        if remaining <= 0.0:
            break
        per_spp = (time.perf_counter() - pass_start) / pass_spp
        pass_spp = int(max(1, min(4 * pass_spp, remaining / per_spp, 1.0 / per_spp)))
    np.save(image_path, (total / spp).astype(np.float32))
    print(json.dumps({"spp": spp, "seconds": elapsed, "startup_seconds": startup, "version": mi.__version__}))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="render a scene with Mitsuba 3 for a time budget")
    parser.add_argument("scene")
    parser.add_argument("seconds", type=float)
    parser.add_argument("variant")
    parser.add_argument("image")
    arguments = parser.parse_args()
    _child(arguments.scene, arguments.seconds, arguments.variant, arguments.image)
