"""The kernels' dispatcher compiles one version per argument type, not per constant value."""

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
