"""A numba-jitted renderer for Mitsuba 3 XML scenes: path tracing, BDPT and ray bundles.

Importing ``renderer`` is cheap: no numba kernel is compiled until a render needs it.
Start with :func:`renderer.scene.load_scene` and :func:`renderer.render.render`, or the
``renderer`` command line (``python -m renderer --help``).
"""

__all__: list[str] = []
