"""Rendering techniques, one module per technique, found by name.

``render(scene, technique="NAME")`` looks ``NAME`` up in the registry of
:mod:`renderer.render`; a name not registered yet is imported as
``renderer.techniques.NAME``, whose module registers its class with
:func:`renderer.render.register_technique`. Adding a technique therefore means adding
one module here; the render loop does not change.
"""
