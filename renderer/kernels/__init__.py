"""All numba code of the renderer, one concept per module (see docs/renderer-kernels.md).

``jit`` (the decorator), ``vec`` (3-tuples), ``rng`` (counter-based numbers), ``frame``,
``geometry``, ``bvh``, ``bsdf``, ``lights``, ``camera``, ``film``, ``mis``, ``path``; ``data``
packs a scene into the :class:`~renderer.kernels.data.KernelScene` every kernel reads.
Nothing here is compiled until first called.
"""
