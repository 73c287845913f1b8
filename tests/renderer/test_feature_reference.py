"""The path tracer against Mitsuba 3 on scenes made for the corners of the XML subset.

The four public scenes use unit rotation axes, no mirroring transform, mesh files with
normals, ``fov_axis="x"`` and a rectangle light. The scenes in ``tests/renderer/features``
(references from ``make_references.py`` there, Mitsuba 3.9.1 ``scalar_rgb``) use the rest:

* ``transforms``: rotations about axes not of unit length (Mitsuba does not normalise
  them), a non-uniform scale of a PLY mesh with normals (little and big endian), an OBJ
  without normals, a light placed by a ``matrix`` with a negative determinant, a
  ``twosided`` room seen from inside, ``roughconductor`` at alpha 0.3 and a ``blendbsdf``,
  ``fov_axis="y"``, ``max_depth`` 5 and ``rr_depth`` 3;
* ``camera-and-emitters``: a portrait film with ``fov_axis="diagonal"``, a camera placed by
  ``rotate`` and ``translate``, a rotated ``cube`` emitter, a ``twosided`` mirror;
* ``mirrored-meshes``: ``fov_axis="smaller"``, mirrored ``cube``, ``rectangle`` and PLY
  mesh, a mirrored OBJ without normals (Mitsuba computes its normals after the transform,
  so it faces inwards and renders black), an OBJ emitter, ``max_depth`` 3, ``rr_depth`` 2.

BDPT (its light-tracing strategies meet the camera model, film shape and ``fov_axis``
from the other side) is held to the same criteria at a quarter of the samples. The
criteria and their false-failure rates are those of ``test_path_reference.py``. The
loader's behaviour before this check existed fails it: with the rotation axis normalised
(``transforms``) or the mirrored mesh's computed normals outward (``mirrored-meshes``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import renderer.scene.transforms as transforms
from renderer.render import render
from renderer.scene import load_scene
from renderer.validation import compare_to_reference
from tests.conftest import long_scale

FEATURES = Path(__file__).parent / "features"
# name: (samples per pixel at scale 1, seed)
SCENES = {"transforms": (512, 21), "camera-and-emitters": (512, 22), "mirrored-meshes": (512, 23)}


def check(name, scene, seed, technique="path", share=1.0):
    spp = max(1, round(SCENES[name][0] * share * long_scale()))
    result = render(scene, technique=technique, spp=spp, seed=seed, progress=False)
    assert result.bad_samples == 0
    meta = json.loads((FEATURES / name / "meta.json").read_text())
    reference = np.load(FEATURES / name / "reference.npy")
    return compare_to_reference(result.image, result.variance, reference, meta["estimated_reference_relmse"])


@pytest.mark.long
@pytest.mark.parametrize("name", list(SCENES))
def test_path_tracer_matches_mitsuba_on_the_feature_scenes(name):
    comparison = check(name, load_scene(FEATURES / name / "scene.xml"), SCENES[name][1])
    print(f"{name}: {comparison.message}")
    assert comparison.passed, f"{name}: {comparison.message}"


@pytest.mark.long
@pytest.mark.parametrize("name", list(SCENES))
def test_bdpt_matches_mitsuba_on_the_feature_scenes(name):
    comparison = check(name, load_scene(FEATURES / name / "scene.xml"), SCENES[name][1] + 10, "bdpt", 0.5)
    print(f"{name}: {comparison.message}")
    assert comparison.passed, f"{name}: {comparison.message}"


@pytest.mark.long
def test_the_check_rejects_a_normalised_rotation_axis(monkeypatch):
    exact = transforms.rotation
    monkeypatch.setattr(transforms, "rotation", lambda axis, angle: exact(np.asarray(axis) / np.linalg.norm(axis), angle))
    comparison = check("transforms", load_scene(FEATURES / "transforms" / "scene.xml"), 24)
    print(comparison.message)
    assert not comparison.blocks_passed, comparison.message


@pytest.mark.long
def test_the_check_rejects_a_mirrored_mesh_facing_outwards():
    scene = load_scene(FEATURES / "mirrored-meshes" / "scene.xml")
    mesh = scene.mesh
    last = mesh.shape == mesh.shape.max()  # the mirrored OBJ without normals
    vertices = np.unique(mesh.triangles[last])
    normals, triangles = mesh.normals.copy(), mesh.triangles.copy()
    normals[vertices] *= -1.0
    triangles[last] = triangles[last][:, ::-1]
    outward = scene._replace(mesh=mesh._replace(normals=normals, triangles=triangles))
    comparison = check("mirrored-meshes", outward, 25)
    print(comparison.message)
    assert not comparison.blocks_passed, comparison.message
