"""Read a Mitsuba 3 scene file (the subset of docs/xml-subset.md) into a :class:`Scene`.

The loader walks the XML tree once: top-level BSDFs with an ``id`` are usable from any
``<ref id=.../>`` in the file, nested BSDFs belong to their shape, every shape becomes
world-space triangles, and everything is merged into the flat arrays of
:mod:`renderer.scene.model`. Whatever lies outside the subset, and every malformed value,
raises :class:`SceneError` naming ``file:line``, the element and what is supported.
"""

from __future__ import annotations

import os

import numpy as np

from .errors import SceneError
from .materials import MaterialTable
from .model import Camera, Emitters, Mesh, Scene
from .obj import load_obj
from .ply import load_ply
from .shapes import cube, rectangle, transformed
from .transforms import parse_transform
from .xmltree import PROPERTY_TAGS, Element, Properties, parse_xml

SHAPES = ("obj", "ply", "rectangle", "cube")
SCENE_CHILDREN = ("integrator", "sensor", "bsdf", "shape")


def load_scene(path: str | os.PathLike) -> Scene:
    """Load the scene file at ``path``; mesh file names are relative to its folder."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as file:
            data = file.read()
    except OSError as exc:
        raise SceneError(f"cannot read scene file: {exc.strerror}", path) from None
    return parse_scene(data, path, os.path.dirname(os.path.abspath(path)))


def parse_scene(text: str | bytes, path: str = "<string>", base_dir: str | os.PathLike = ".") -> Scene:
    """Load a scene from XML text; ``path`` labels messages, ``base_dir`` anchors mesh files."""
    return _SceneBuilder(parse_xml(text, path), os.fspath(base_dir)).build()


class _SceneBuilder:
    """One pass over the document's elements, collecting shapes, materials and settings."""

    def __init__(self, root: Element, base_dir: str) -> None:
        self.root = root
        self.base_dir = base_dir
        self.ids = _collect_ids(root)
        self.materials = MaterialTable(self.ids)
        self.meshes: list = []
        self.triangle_material: list[int] = []
        self.triangle_emitter: list[int] = []
        self.shape_names: list[str] = []
        self.radiance: list[np.ndarray] = []
        self.integrator: tuple[int, int] | None = None
        self.camera: Camera | None = None

    def build(self) -> Scene:
        root = self.root
        if root.tag != "scene":
            raise root.error("the document element must be <scene>")
        root.check_attrs(("version",))
        version = root.attr("version")
        if version.split(".")[0] not in ("2", "3"):
            raise root.error(f"scene version '{version}' is not supported", "2.x, 3.x")
        for child in root.children:
            self._scene_child(child)
        if self.camera is None:
            raise root.error("the scene has no <sensor type='perspective'>")
        if not self.meshes:
            raise root.error("the scene has no shapes")
        max_depth, rr_depth = self.integrator or (-1, 5)
        return Scene(
            mesh=self._merged_mesh(),
            materials=self.materials.arrays(),
            emitters=Emitters(np.array(self.radiance, dtype=np.float64).reshape(-1, 3)),
            camera=self.camera,
            max_depth=max_depth,
            rr_depth=rr_depth,
            name=root.path,
            material_names=tuple(self.materials.names),
            shape_names=tuple(self.shape_names),
        )

    def _scene_child(self, child: Element) -> None:
        if child.tag == "integrator":
            if self.integrator is not None:
                raise child.error("a second <integrator>")
            self.integrator = _integrator(child)
        elif child.tag == "sensor":
            if self.camera is not None:
                raise child.error("a second <sensor> (one camera per scene is supported)")
            self.camera = _camera(child)
        elif child.tag == "bsdf":
            self.materials.row(child, child.attrs.get("id", f"bsdf@{child.line}"))
        elif child.tag == "shape":
            self._shape(child)
        elif child.tag == "emitter":
            raise child.error("emitters outside a shape are not supported", "<emitter type='area'> nested in a <shape>")
        elif child.tag == "default":
            raise child.error("<default> parameters are not supported: write the values in place")
        else:
            raise child.error(f"unsupported element <{child.tag}> in <scene>", ", ".join(SCENE_CHILDREN))

    def _shape(self, element: Element) -> None:
        element.check_attrs(("type", "id", "name"))
        kind = element.attr("type")
        if kind not in SHAPES:
            raise element.error(f"unsupported shape type '{kind}'", ", ".join(SHAPES))
        label = element.attrs.get("id", f"{kind}@{element.line}")
        props = Properties(element)
        if kind in ("obj", "ply"):
            mesh = self._mesh_file(props, kind)
        else:
            mesh = rectangle() if kind == "rectangle" else cube()
        to_world = props.transform("to_world")
        props.finish()
        if to_world is not None:
            mesh = transformed(mesh, parse_transform(to_world))

        bsdf_elements, emitter_elements = [], []
        for child in element.children:
            if child.tag in ("bsdf", "ref"):
                bsdf_elements.append(child)
            elif child.tag == "emitter":
                emitter_elements.append(child)
            elif child.tag not in PROPERTY_TAGS:
                raise child.error(f"unsupported element <{child.tag}> in a shape", "<bsdf>, <ref>, <emitter>, <transform name='to_world'>")
        if len(bsdf_elements) > 1:
            raise bsdf_elements[1].error("a shape takes one BSDF")
        if len(emitter_elements) > 1:
            raise emitter_elements[1].error("a shape takes one emitter")
        if bsdf_elements:
            material = self.materials.row(bsdf_elements[0], f"{label}/bsdf")
        else:
            material = self.materials.default_diffuse()
        emitter = -1
        if emitter_elements:
            emitter = len(self.radiance)
            self.radiance.append(_area_emitter(emitter_elements[0]))

        count = len(mesh.triangles)
        self.meshes.append(mesh)
        self.triangle_material.append(np.full(count, material, dtype=np.int32))
        self.triangle_emitter.append(np.full(count, emitter, dtype=np.int32))
        self.shape_names.append(label)

    def _mesh_file(self, props: Properties, kind: str):
        filename = props.string("filename")
        full = os.path.join(self.base_dir, filename)
        if not os.path.isfile(full):
            raise props.item("filename").error(f"mesh file '{filename}' not found (looked for {full})")
        return load_obj(full) if kind == "obj" else load_ply(full)

    def _merged_mesh(self) -> Mesh:
        offsets = np.cumsum([0] + [len(m.positions) for m in self.meshes[:-1]])
        triangles = np.concatenate([m.triangles + off for m, off in zip(self.meshes, offsets)])
        shape = np.concatenate([np.full(len(m.triangles), i, dtype=np.int32) for i, m in enumerate(self.meshes)])
        return Mesh(
            positions=np.ascontiguousarray(np.concatenate([m.positions for m in self.meshes]), dtype=np.float64),
            normals=np.ascontiguousarray(np.concatenate([m.normals for m in self.meshes]), dtype=np.float64),
            triangles=np.ascontiguousarray(triangles, dtype=np.int32),
            material=np.concatenate(self.triangle_material),
            emitter=np.concatenate(self.triangle_emitter),
            shape=shape,
        )


def _collect_ids(root: Element) -> dict[str, Element]:
    """Every element with an ``id`` (at any depth), refusing duplicates."""
    ids: dict[str, Element] = {}
    stack = [root]
    while stack:
        element = stack.pop()
        if element.tag not in ("ref", *PROPERTY_TAGS) and "id" in element.attrs:
            key = element.attrs["id"]
            if key in ids:
                raise element.error(f"id '{key}' is already used on line {ids[key].line}")
            ids[key] = element
        stack.extend(reversed(element.children))
    return ids


def _objects(element: Element, allowed: tuple[str, ...]) -> dict[str, list[Element]]:
    """The non-property children of ``element`` grouped by tag, refusing other tags."""
    found: dict[str, list[Element]] = {tag: [] for tag in allowed}
    for child in element.children:
        if child.tag in PROPERTY_TAGS:
            continue
        if child.tag not in allowed:
            raise child.error(f"unsupported element <{child.tag}> in {element.describe()}", ", ".join(f"<{t}>" for t in allowed) or "none")
        found[child.tag].append(child)
    return found


def _single(element: Element, tag: str, found: dict[str, list[Element]], required: str | None) -> Element | None:
    items = found[tag]
    if len(items) > 1:
        raise items[1].error(f"a second <{tag}> in {element.describe()}")
    if not items and required:
        raise element.error(required)
    return items[0] if items else None


def _typed(element: Element, supported: tuple[str, ...]) -> str:
    element.check_attrs(("type", "id", "name"))
    kind = element.attr("type")
    if kind not in supported:
        raise element.error(f"unsupported {element.tag} type '{kind}'", ", ".join(supported))
    return kind


def _integrator(element: Element) -> tuple[int, int]:
    """(max_depth, rr_depth) of ``<integrator type='path'>``."""
    _typed(element, ("path",))
    _objects(element, ())
    props = Properties(element)
    max_depth = props.integer("max_depth", -1)
    rr_depth = props.integer("rr_depth", 5)
    if props.boolean("hide_emitters", False):
        raise props.item("hide_emitters").error("hide_emitters = true is not supported")
    props.finish()
    if max_depth < -1 or max_depth == 0:
        raise element.error(f"max_depth must be -1 (unbounded) or positive, got {max_depth}")
    if rr_depth < 1:
        raise element.error(f"rr_depth must be positive, got {rr_depth}")
    return max_depth, rr_depth


def _camera(element: Element) -> Camera:
    """The pinhole camera of ``<sensor type='perspective'>`` with its film."""
    _typed(element, ("perspective",))
    found = _objects(element, ("film", "sampler"))
    props = Properties(element)
    fov = props.float("fov")
    fov_axis = props.string("fov_axis", "x")
    near_clip = props.float("near_clip", 0.01)
    to_world = props.transform("to_world")
    props.finish()
    width, height = _film(_single(element, "film", found, "the sensor has no <film type='hdrfilm'>"))
    sampler = _single(element, "sampler", found, None)
    if sampler is not None:
        _sampler(sampler)
    if not 0.0 < fov < 180.0:
        raise props.item("fov").error(f"fov must lie in (0, 180) degrees, got {fov}")
    if near_clip <= 0.0:
        raise props.item("near_clip").error(f"near_clip must be positive, got {near_clip}")
    try:
        fov_x = _horizontal_fov(np.radians(fov), fov_axis, width, height)
    except ValueError as exc:
        raise props.item("fov_axis").error(str(exc), "x, y, smaller, larger, diagonal") from None

    matrix = np.eye(4) if to_world is None else parse_transform(to_world).matrix
    lengths = np.linalg.norm(matrix[:3, :3], axis=0)
    axes = matrix[:3, :3] / lengths
    if not np.allclose(axes.T @ axes, np.eye(3), atol=1e-6) or np.ptp(lengths) > 1e-6 * lengths.max():
        raise (to_world or element).error("the sensor's to_world must be rigid (lookat, rotate about a unit axis, translate, uniform scale)")
    return Camera(
        origin=np.ascontiguousarray(matrix[:3, 3]),
        left=np.ascontiguousarray(axes[:, 0]),
        up=np.ascontiguousarray(axes[:, 1]),
        direction=np.ascontiguousarray(axes[:, 2]),
        fov_x=float(fov_x),
        width=width,
        height=height,
        near_clip=near_clip,
    )


def _horizontal_fov(fov: float, axis: str, width: int, height: int) -> float:
    """The full horizontal angle of a field of view ``fov`` measured along ``axis``."""
    if axis == "smaller":
        axis = "x" if width <= height else "y"
    elif axis == "larger":
        axis = "x" if width >= height else "y"
    half = np.tan(fov / 2.0)
    if axis == "x":
        return fov
    if axis == "y":
        return 2.0 * np.arctan(half * width / height)
    if axis == "diagonal":
        return 2.0 * np.arctan(half * width / np.hypot(width, height))
    raise ValueError(f"unknown fov_axis '{axis}'")


def _film(element: Element) -> tuple[int, int]:
    _typed(element, ("hdrfilm",))
    found = _objects(element, ("rfilter",))
    props = Properties(element)
    width, height = props.integer("width", 768), props.integer("height", 576)
    props.finish()
    if width < 1 or height < 1:
        raise element.error(f"film size must be positive, got {width}x{height}")
    rfilter = _single(element, "rfilter", found, "the film needs <rfilter type='box'/> (Mitsuba's default gaussian filter is not supported)")
    _typed(rfilter, ("box",))
    _objects(rfilter, ())
    Properties(rfilter).finish()
    return width, height


def _sampler(element: Element) -> None:
    """Check ``<sampler type='independent'>``; its sample count is only nominal here."""
    _typed(element, ("independent",))
    _objects(element, ())
    props = Properties(element)
    props.integer("sample_count", 4)
    props.integer("seed", 0)
    props.finish()


def _area_emitter(element: Element) -> np.ndarray:
    _typed(element, ("area",))
    _objects(element, ())
    props = Properties(element)
    radiance = props.rgb("radiance")
    props.finish()
    if np.any(radiance < 0.0):
        raise props.item("radiance").error("radiance must be non-negative")
    return radiance
