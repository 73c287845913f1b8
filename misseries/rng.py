"""One seed helper for the whole library: every random stream comes from here.

Any seed argument (``None``, an int, a ``SeedSequence``, a ``Generator``) is normalized by
:func:`as_generator`; independent streams for batches or techniques come from
:func:`spawn`, which uses ``SeedSequence.spawn`` so that the streams do not overlap and do
not depend on how many were asked for before.
"""

from __future__ import annotations

import numpy as np

SeedLike = int | np.random.SeedSequence | np.random.Generator | None


def as_seed_sequence(seed: SeedLike) -> np.random.SeedSequence:
    """The ``SeedSequence`` behind ``seed`` (a Generator contributes its own spawned child)."""
    if isinstance(seed, np.random.SeedSequence):
        return seed
    if isinstance(seed, np.random.Generator):
        return seed.bit_generator.seed_seq.spawn(1)[0]
    if seed is None or isinstance(seed, (int, np.integer)):
        if seed is not None and seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed}")
        return np.random.SeedSequence(seed)
    raise ValueError(f"seed must be None, an int, a SeedSequence or a Generator, got {type(seed).__name__}")


def as_generator(seed: SeedLike) -> np.random.Generator:
    """A ``Generator`` for ``seed``; a Generator passed in is returned as it is."""
    if isinstance(seed, np.random.Generator):
        return seed
    return np.random.Generator(np.random.PCG64(as_seed_sequence(seed)))


def spawn(seed: SeedLike, count: int) -> list[np.random.Generator]:
    """``count`` independent generators derived from ``seed`` (``SeedSequence.spawn``)."""
    if count < 0:
        raise ValueError(f"count must be >= 0, got {count}")
    return [np.random.Generator(np.random.PCG64(child)) for child in as_seed_sequence(seed).spawn(count)]
