"""Where a first run's compile time goes: numba compile seconds per kernel, and repeated versions.

Runs one ``renderer`` command line in this process with numba's compile events recorded, then
prints the kernels that took longest to compile (their own seconds, callees excluded, and with
callees) and every kernel compiled for more than one signature, with the arguments that differ.
A kernel compiled twice for the same work (an ``int32`` here and an ``int64`` there) costs a
user's first render a second compilation; this report is how such cases are found.

Give the command an empty cache, or it measures cache loads instead::

    NUMBA_CACHE_DIR=$(mktemp -d) PYTHONPATH=. python examples/compile_report.py \\
        render cornell-glossy --technique combined --time 2 -q -o /tmp/glossy.exr

Final line: ``compile_seconds=<sum over kernels of their own seconds> versions=<kernels
compiled> repeated=<versions beyond the first of each kernel>``.
"""

from __future__ import annotations

import sys
import time
from collections import defaultdict

from numba.core import event

TOP = 25


class CompileRecorder(event.Listener):
    """Collects numba's ``numba:compile`` events: seconds per kernel, own and with callees."""

    def __init__(self):
        self.open = []  # [kernel name, start time, seconds spent in callees]
        self.own = defaultdict(float)
        self.total = defaultdict(float)
        self.signatures = defaultdict(list)

    def on_start(self, ev):
        function = ev.data["dispatcher"].py_func
        self.open.append([f"{function.__module__}.{function.__qualname__}", time.perf_counter(), 0.0])

    def on_end(self, ev):
        name, started, in_callees = self.open.pop()
        seconds = time.perf_counter() - started
        self.own[name] += seconds - in_callees
        self.total[name] += seconds
        self.signatures[name].append(tuple(str(a) for a in ev.data["args"]))
        if self.open:
            self.open[-1][2] += seconds


def differing_arguments(signatures: list[tuple[str, ...]]) -> list[str]:
    """``position: type | type`` for each argument position whose type differs between signatures."""
    lines = []
    for position in range(max(len(s) for s in signatures)):
        seen = sorted({s[position] for s in signatures if len(s) > position})
        if len(seen) > 1:
            lines.append(f"{position}: " + " | ".join(t if len(t) <= 60 else t[:57] + "..." for t in seen))
    return lines


def main(argv: list[str]) -> None:
    from renderer.cli import main as renderer_main

    recorder = CompileRecorder()
    event.register("numba:compile", recorder)
    renderer_main(argv)
    print(f"\n{'own s':>8} {'with callees':>13}  kernel (top {TOP} by own seconds)")
    for name, seconds in sorted(recorder.own.items(), key=lambda item: -item[1])[:TOP]:
        print(f"{seconds:8.2f} {recorder.total[name]:13.2f}  {name}")
    repeated = {n: s for n, s in recorder.signatures.items() if len(s) > 1 and not n.startswith("numba.")}
    print(f"\nkernels of this project compiled for more than one signature: {len(repeated)}")
    for name, signatures in sorted(repeated.items(), key=lambda item: -recorder.own[item[0]]):
        print(f"{len(signatures)} versions, {recorder.own[name]:.2f} s: {name}")
        for line in differing_arguments(signatures):
            print(f"    argument {line}")
    versions = sum(len(s) for s in recorder.signatures.values())
    extra = sum(len(s) - 1 for s in repeated.values())
    print(f"compile_seconds={sum(recorder.own.values()):.2f} versions={versions} repeated={extra}")


if __name__ == "__main__":
    main(sys.argv[1:])
