"""The one numba decorator of the core: every kernel is compiled with these options.

``cache=True`` keeps machine code on disk (``NUMBA_CACHE_DIR``), so only the first run after a
change pays the compile time; ``fastmath`` stays off so that the non-finite guards hold.

Kernels are :class:`TypeDispatcher` objects: numba's own dispatcher compiles a kernel called
from another kernel once per *constant* an argument takes (``f(x, 0)`` and ``f(x, 1)`` are two
compilations, typed ``Literal[int](0)`` and ``Literal[int](1)``, besides the one for ``int64``),
and compilation is most of a first run's time.

numba checks a cached kernel only against its own file: a kernel that calls (and so holds the
compiled code of) a function of another module would load, after that module changed, with
the old callee inside, silently (``tests/core/test_jit.py``). So the cache
of every kernel here is also keyed on the sources of the packages it can reach
(:class:`ProjectCache`): this package, the top-level package the kernel is defined in, and
every package of kernels its module refers to (a test's or a script's kernel that calls the
renderer's). An edit to any of their Python files recompiles the kernels on their next call.

A kernel's cache index lists the argument types of every version compiled, pickled: a version
compiled for a type of a test or a script (a tuple class of its own) names that module, and
numba alone then fails with ``ModuleNotFoundError`` in every process that cannot import it,
at the kernel's first call. Here such an index reads as empty (:class:`ForgivingIndex`): the
kernel compiles anew and the index is rewritten without the foreign versions.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import inspect
from pathlib import Path

from numba.core import types
from numba.core.caching import FunctionCache, IndexDataCacheFile
from numba.core.registry import CPUDispatcher
from numba.core.typing import templates

_OPTIONS = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}


class TypeDispatcher(CPUDispatcher):
    """A CPU dispatcher that compiles one version per argument type, not per constant value.

    A call from compiled code with a constant argument is typed with the constant's plain
    type (``int64`` for ``Literal[int](0)``), so every call site of the same types shares one
    compilation. (Kernels here never branch on the value of a constant argument at compile
    time, which is what numba's literal versions are for.)
    """

    def get_call_template(self, args, kws):
        pysig, args = self._compiler.fold_argument_types(args, kws)
        if self._can_compile:
            self.compile(tuple(types.unliteral(a) for a in args))
        template = templates.make_concrete_template(f"CallTemplate({self.py_func.__name__})",
                                                    key=self.py_func.__name__, signatures=self.nopython_signatures)
        return template, pysig, args, {}


@functools.lru_cache(maxsize=None)
def package_sources_hash(package: str) -> str:
    """SHA-256 over the paths and contents of every ``.py`` file of ``package`` ('' if it has no folder)."""
    try:
        folders = [Path(folder) for folder in importlib.import_module(package).__path__]
    except (ImportError, AttributeError):  # a plain module or a script: its own file's stamp covers it
        return ""
    digest = hashlib.sha256()
    for folder in folders:
        for path in sorted(folder.rglob("*.py")):
            digest.update(str(path.relative_to(folder)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()


_KERNEL_PACKAGES: set[str] = set()  # top-level packages (or modules) that define kernels


def _top_level(module_name: str) -> str:
    return module_name.partition(".")[0]


def reachable_packages(function) -> list[str]:
    """The top-level packages whose kernels ``function`` may call: this one, its own, and those
    of kernels its module's globals refer to (modules, kernels, functions, by their module)."""
    names = {_top_level(__name__), _top_level(function.__module__)}
    for value in function.__globals__.values():
        module = value.__name__ if inspect.ismodule(value) else getattr(getattr(value, "py_func", value), "__module__", None)
        if isinstance(module, str) and _top_level(module) in _KERNEL_PACKAGES:
            names.add(_top_level(module))
    return sorted(names)


class ForgivingIndex(IndexDataCacheFile):
    """A cache index that reads as empty when it names a module this process cannot import."""

    def _load_index(self):
        try:
            return super()._load_index()
        except (ImportError, AttributeError):  # a version for a type of a test's or a script's module
            return {}


class ProjectCache(FunctionCache):
    """numba's on-disk cache of a kernel, keyed also on the sources of the packages it can call into."""

    def __init__(self, py_func):
        super().__init__(py_func)
        self._cache_file.__class__ = ForgivingIndex  # the same file, read forgivingly

    def _index_key(self, sig, codegen):
        packages = reachable_packages(self._py_func)
        return super()._index_key(sig, codegen) + tuple(package_sources_hash(name) for name in packages)


def compile_kernel(function, cache: bool = True, **options) -> TypeDispatcher:
    """``function`` as a nopython kernel with ``options`` (numba's target options), like ``njit``."""
    options = {"nopython": True, "boundscheck": None, **options}
    kernel = TypeDispatcher(py_func=function, locals={}, targetoptions=options)
    _KERNEL_PACKAGES.add(_top_level(function.__module__))
    if cache:
        kernel._cache = ProjectCache(function)  # what Dispatcher.enable_caching does, with our cache
    return kernel


def jit(function):
    """Compile ``function`` as a cached, GIL-free nopython kernel."""
    return compile_kernel(function, **_OPTIONS)


def parallel_jit(function):
    """Like :func:`jit`, with ``prange`` loops run on numba's threads (``NUMBA_NUM_THREADS``)."""
    return compile_kernel(function, parallel=True, **_OPTIONS)


def inline_jit(function):
    """Like :func:`jit`, and inlined into numba callers (no call or reference-count overhead)."""
    return compile_kernel(function, inline="always", **_OPTIONS)
