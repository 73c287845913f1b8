"""The kernels' dispatcher: one version per argument type, not per constant value; caches that see their callees."""

import os
import subprocess
import sys
from pathlib import Path

from numba import njit, types

from misseries.kernels.jit import compile_kernel


def _callers(decorate):
    @decorate
    def add(x, k):
        return x + k

    @decorate
    def caller(x):
        return add(x, 0) + add(x, 1) + add(x, x)

    return add, caller


def test_calls_with_constant_arguments_share_one_compilation():
    add, caller = _callers(lambda f: compile_kernel(f, cache=False))
    assert caller(2) == 2 + 3 + 4
    assert add.signatures == [(types.int64, types.int64)]


def test_numba_alone_compiles_once_per_constant():
    """Why the dispatcher exists: plain ``njit`` compiles ``add`` three times for the same call."""
    add, caller = _callers(njit)
    assert caller(2) == 2 + 3 + 4
    assert len(add.signatures) == 3


_CALLEE = "from misseries.kernels.jit import jit\n\n\n@jit\ndef value():\n    return {}\n"
_CALLER = ("from misseries.kernels.jit import jit\nfrom edited.callee import value\n\n\n"
           "@jit\ndef twice():\n    return 2 * value()\n")


def _run_caller(tmp_path):
    """A fresh process calls the caller kernel (on-disk cache in ``tmp_path``); its result and cache log."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(Path(__file__).parents[2])]),
           "NUMBA_CACHE_DIR": str(tmp_path / "cache"), "NUMBA_DEBUG_CACHE": "1"}
    done = subprocess.run([sys.executable, "-c", "from edited.caller import twice; print('result', twice())"],
                          env=env, capture_output=True, text=True, check=True)
    return int(done.stdout.split("result")[-1]), done.stdout


def test_a_cached_kernel_is_recompiled_when_a_module_it_calls_changes(tmp_path):
    """numba alone checks a cached kernel against its own file only: the caller, whose file did not
    change, would load with the old callee compiled into it and return 2 instead of 6."""
    package = tmp_path / "edited"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "caller.py").write_text(_CALLER)
    (package / "callee.py").write_text(_CALLEE.format(1))
    assert _run_caller(tmp_path)[0] == 2
    result, log = _run_caller(tmp_path)  # unchanged sources: the kernels come from the cache
    assert result == 2 and "data loaded" in log and "data saved" not in log
    (package / "callee.py").write_text(_CALLEE.format(3))
    assert _run_caller(tmp_path)[0] == 6


_SCRIPT = ("from misseries.kernels.jit import jit\nimport edited.callee as callee\n\n\n"
           "@jit\ndef thrice():\n    return 3 * callee.value()\n")


def test_a_kernel_outside_any_package_sees_the_package_it_calls(tmp_path):
    """A script's (or a test's) kernel that calls a package's kernel through a module reference is
    recompiled when that package changes: keyed on its own package only, it returned 3 instead of 9."""
    package = tmp_path / "edited"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "callee.py").write_text(_CALLEE.format(1))
    (tmp_path / "script.py").write_text(_SCRIPT)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(Path(__file__).parents[2])]),
           "NUMBA_CACHE_DIR": str(tmp_path / "cache"), "NUMBA_DEBUG_CACHE": "1"}

    def run():
        done = subprocess.run([sys.executable, "-c", "from script import thrice; print('result', thrice())"],
                              env=env, capture_output=True, text=True, check=True)
        return int(done.stdout.split("result")[-1]), done.stdout

    assert run()[0] == 3
    result, log = run()
    assert result == 3 and "data loaded" in log and "data saved" not in log
    (package / "callee.py").write_text(_CALLEE.format(3))
    assert run()[0] == 9


_TYPED_CALLEE = "from misseries.kernels.jit import jit\n\n\n@jit\ndef first(pair):\n    return pair[0]\n"
_OWN_TYPE = ("from typing import NamedTuple\n\nfrom edited.callee import first\n\n\n"
             "class Pair(NamedTuple):\n    a: float\n    b: float\n\n\nprint('result', first(Pair(4.0, 5.0)))\n")


def test_a_kernel_compiled_for_a_scripts_own_type_still_loads_where_that_script_is_unknown(tmp_path):
    """The callee's index then names the script's tuple class; numba alone raised ModuleNotFoundError
    in the next process (which cannot import the script) before it could compile its own version."""
    package = tmp_path / "edited"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "callee.py").write_text(_TYPED_CALLEE)
    scripts = tmp_path / "scripts"
    scripts.mkdir()
    (scripts / "own_type.py").write_text(_OWN_TYPE)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache"), "NUMBA_DEBUG_CACHE": "1"}

    def run(command, *path):
        env["PYTHONPATH"] = os.pathsep.join([*map(str, path), str(tmp_path), str(Path(__file__).parents[2])])
        done = subprocess.run([sys.executable, "-c", command], env=env, capture_output=True, text=True, check=True)
        return float(done.stdout.split("result")[-1]), done.stdout

    assert run("import own_type", scripts)[0] == 4.0
    result, log = run("from edited.callee import first; print('result', first((6.0, 7.0)))")
    assert result == 6.0 and "data saved" in log
    result, log = run("from edited.callee import first; print('result', first((6.0, 7.0)))")
    assert result == 6.0 and "data loaded" in log and "data saved" not in log  # the rewritten index serves
