"""Benchmarks run by ``renderer bench PART``: one module per part, found by name.

A part is a module ``renderer/bench/<name>.py`` (or a part registered with
:func:`register_part`) that defines

* ``DESCRIPTION``: one line for ``renderer bench``'s list;
* ``add_arguments(parser)`` (optional): its command-line options;
* ``run(args) -> dict``: runs the benchmark, printing what it measures as it goes, and
  returns the figures for the final machine-readable line.

:func:`run_part` prints that final line as ``key=value key=value ...``; speed is only
ever reported this way, never asserted in tests. Adding a part means adding a module.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import time
from typing import Callable, NamedTuple


class Part(NamedTuple):
    """A benchmark part: its name, a one-line description, options and the run function."""

    name: str
    description: str
    add_arguments: Callable[[argparse.ArgumentParser], None] | None
    run: Callable[[argparse.Namespace], dict]


_REGISTERED: dict[str, Part] = {}


def register_part(name: str, run: Callable[[argparse.Namespace], dict], description: str = "", add_arguments=None) -> Part:
    """Make ``run`` available as the part ``name`` (for parts that do not live in this package)."""
    part = Part(name, description, add_arguments, run)
    _REGISTERED[name] = part
    return part


def _module_part(name: str) -> Part:
    module = importlib.import_module(f"{__name__}.{name}")
    if not hasattr(module, "run"):
        raise ValueError(f"bench part module {module.__name__} has no run(args) function")
    return Part(name, getattr(module, "DESCRIPTION", ""), getattr(module, "add_arguments", None), module.run)


def part_names() -> list[str]:
    """The names of every part: the modules of this package and the registered ones."""
    modules = {m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_")}
    return sorted(modules | set(_REGISTERED))


def parts() -> dict[str, Part]:
    """Every part by name (importing the part modules)."""
    return {name: get_part(name) for name in part_names()}


def get_part(name: str) -> Part:
    """The part called ``name``; ``ValueError`` listing the parts when there is none."""
    if name in _REGISTERED:
        return _REGISTERED[name]
    if name not in part_names():
        raise ValueError(f"bench: unknown part '{name}'; the parts are {', '.join(part_names())}")
    return _module_part(name)


def format_figures(figures: dict) -> str:
    """The final line: ``key=value`` pairs, floats with 6 significant digits."""
    def text(value) -> str:
        return f"{value:.6g}" if isinstance(value, float) else str(value)

    for key in figures:
        if not key.isidentifier():
            raise ValueError(f"bench: figure name {key!r} is not an identifier")
    return " ".join(f"{key}={text(value)}" for key, value in figures.items())


def run_part(name: str, argv: list[str] | None = None) -> dict:
    """Parse ``argv`` with the part's options, run it, print the final ``key=value`` line."""
    part = get_part(name)
    parser = argparse.ArgumentParser(prog=f"renderer bench {name}", description=part.description)
    if part.add_arguments is not None:
        part.add_arguments(parser)
    args = parser.parse_args(argv or [])
    start = time.perf_counter()
    figures = dict(part.run(args))
    print(f"# bench {name}: {time.perf_counter() - start:.1f} s")
    print(format_figures(figures), flush=True)
    return figures
