"""examples/bench_wavefront_shading.py: its batch kernels give the per-hit kernels' bits.

The benchmark's speed-up is only meaningful if both sides compute the same thing; it checks
that itself before timing (and exits with an error if not). This test runs the script as its
users do, on an odd batch (the vectorised loops' remainder) and on several seeds. In a
subprocess, not imported: numba's cache of the example's kernels records the module they
were compiled in, and a copy imported under another name than ``__main__`` would leave a
cache that the script itself then cannot load.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

_EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "bench_wavefront_shading.py"


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_batches_give_the_per_hit_bits(seed):
    run = subprocess.run([sys.executable, str(_EXAMPLE), "--batch", "37", "--rounds", "2", "--repeats", "1",
                          "--seed", str(seed)], capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    assert run.stdout.splitlines()[-1].startswith("wavefront_shading_speedup=")
