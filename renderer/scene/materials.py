"""BSDF elements flattened into the material table of :class:`renderer.scene.model.Materials`.

Supported (Mitsuba 3 names and defaults):

* ``diffuse``: ``reflectance`` (rgb, default 0.5).
* ``conductor``: ``material`` = ``none`` (the default; Fresnel = 1, an ideal mirror),
  ``specular_reflectance`` (rgb, default 1).
* ``roughconductor``: ``material`` = ``none``, ``distribution`` = ``ggx`` (must be given:
  Mitsuba's default is Beckmann, which is not supported), ``alpha`` (default 0.1, used as
  is), ``specular_reflectance`` (rgb, default 1).
* ``blendbsdf``: ``weight`` (share of the *second* nested BSDF, default 0.5) and exactly
  two nested leaf BSDFs (not a blend, not ``twosided``: wrap the blend instead).
* ``twosided``: one nested BSDF of any other kind; both sides then reflect alike.

A BSDF used through several ``<ref>`` shares one row; ``twosided`` adds a row that copies
its child's with the flag set, so the child stays usable one-sided elsewhere.
"""

from __future__ import annotations

import numpy as np

from .model import BLEND, CONDUCTOR, DIFFUSE, ROUGH_CONDUCTOR, Materials
from .xmltree import PROPERTY_TAGS, Element, Properties

BSDFS = ("diffuse", "conductor", "roughconductor", "blendbsdf", "twosided")
_LEAVES = ("diffuse", "conductor", "roughconductor")


class MaterialTable:
    """Rows of the material table, built on demand from BSDF elements and references."""

    def __init__(self, ids: dict[str, Element]) -> None:
        self.ids = ids
        self.names: list[str] = []
        self._rows: list[tuple[int, np.ndarray, float, float, tuple[int, int], int]] = []
        self._row_of: dict[int, int] = {}
        self._default: int | None = None

    def row(self, element: Element, label: str) -> int:
        """The row of a ``<bsdf>`` or ``<ref>`` element, adding it (and its children) once."""
        element = self.resolve(element)
        if id(element) not in self._row_of:
            self._row_of[id(element)] = self._build(element, element.attrs.get("id", label))
        return self._row_of[id(element)]

    def resolve(self, element: Element) -> Element:
        """Follow a ``<ref id=.../>`` to the BSDF it names."""
        if element.tag != "ref":
            return element
        element.check_attrs(("id", "name"))
        if element.children:
            raise element.error("<ref> has no children")
        key = element.attr("id")
        target = self.ids.get(key)
        if target is None:
            known = ", ".join(sorted(k for k, e in self.ids.items() if e.tag == "bsdf")) or "none"
            raise element.error(f"reference to unknown id '{key}'", f"BSDF ids in this file: {known}")
        if target.tag != "bsdf":
            raise element.error(f"id '{key}' names a <{target.tag}> (line {target.line}), not a <bsdf>")
        return target

    def default_diffuse(self) -> int:
        """Mitsuba's BSDF for a shape without one: diffuse with reflectance 0.5."""
        if self._default is None:
            self._default = self._add("default-diffuse", DIFFUSE, np.full(3, 0.5))
        return self._default

    def arrays(self) -> Materials:
        """The table as the contiguous arrays of :class:`Materials`."""
        kind, reflectance, alpha, weight, children, twosided = zip(*self._rows)
        return Materials(
            kind=np.array(kind, dtype=np.int32),
            reflectance=np.array(reflectance, dtype=np.float64).reshape(-1, 3),
            alpha=np.array(alpha, dtype=np.float64),
            weight=np.array(weight, dtype=np.float64),
            children=np.array(children, dtype=np.int32).reshape(-1, 2),
            twosided=np.array(twosided, dtype=np.int32),
        )

    def _add(self, name, kind, reflectance=np.zeros(3), alpha=0.0, weight=0.0, children=(-1, -1), twosided=0) -> int:
        self.names.append(name)
        self._rows.append((kind, np.asarray(reflectance, dtype=np.float64), alpha, weight, children, twosided))
        return len(self._rows) - 1

    def _build(self, element: Element, label: str) -> int:
        if element.tag != "bsdf":
            raise element.error(f"expected a <bsdf>, found <{element.tag}>")
        element.check_attrs(("type", "id", "name"))
        kind = element.attr("type")
        if kind not in BSDFS:
            raise element.error(f"unsupported BSDF type '{kind}'", ", ".join(BSDFS))
        nested = [child for child in element.children if child.tag not in PROPERTY_TAGS]
        for child in nested:
            if child.tag not in ("bsdf", "ref") or kind in _LEAVES:
                allowed = "none" if kind in _LEAVES else "<bsdf>, <ref>"
                raise child.error(f"unsupported element <{child.tag}> in {element.describe()}", allowed)
        props = Properties(element)
        if kind == "blendbsdf":
            return self._blend(element, props, nested, label)
        if kind == "twosided":
            return self._twosided(element, props, nested, label)
        row = self._leaf(kind, props, label)
        props.finish()
        return row

    def _leaf(self, kind: str, props: Properties, label: str) -> int:
        if kind == "diffuse":
            reflectance = _non_negative(props, "reflectance", props.rgb("reflectance", (0.5, 0.5, 0.5)))
            return self._add(label, DIFFUSE, reflectance)
        material = props.string("material", "none")
        if material != "none":
            raise props.item("material").error(f"conductor material '{material}' is not supported", "none (a perfect mirror, Fresnel = 1)")
        reflectance = _non_negative(props, "specular_reflectance", props.rgb("specular_reflectance", (1.0, 1.0, 1.0)))
        if kind == "conductor":
            return self._add(label, CONDUCTOR, reflectance)
        distribution = props.string("distribution", "beckmann")
        if distribution != "ggx":
            raise props.item("distribution").error(
                f"microfacet distribution '{distribution}' is not supported (Mitsuba's default is beckmann)", "ggx"
            )
        alpha = props.float("alpha", 0.1)
        if not alpha > 0.0:
            raise props.item("alpha").error(f"alpha must be positive, got {alpha}")
        return self._add(label, ROUGH_CONDUCTOR, reflectance, alpha=alpha)

    def _blend(self, element: Element, props: Properties, nested: list[Element], label: str) -> int:
        weight = props.float("weight", 0.5)
        props.finish()
        if not 0.0 <= weight <= 1.0:
            raise props.item("weight").error(f"weight must lie in [0, 1], got {weight}")
        if len(nested) != 2:
            raise element.error(f"a blendbsdf takes exactly two nested BSDFs, found {len(nested)}")
        children = []
        for index, child in enumerate(nested):
            target = self.resolve(child)
            if target.attrs.get("type") in ("blendbsdf", "twosided"):
                raise child.error(
                    f"a {target.attrs['type']} nested in a blendbsdf is not supported",
                    "diffuse, conductor, roughconductor (wrap the blendbsdf in twosided instead)",
                )
            children.append(self.row(child, f"{label}/{index}"))
        return self._add(label, BLEND, weight=weight, children=tuple(children))

    def _twosided(self, element: Element, props: Properties, nested: list[Element], label: str) -> int:
        props.finish()
        if len(nested) != 1:
            raise element.error(f"twosided takes exactly one nested BSDF (the same on both sides), found {len(nested)}")
        target = self.resolve(nested[0])
        if target.attrs.get("type") == "twosided":
            raise nested[0].error("twosided of a twosided BSDF")
        kind, reflectance, alpha, weight, children, _ = self._rows[self.row(nested[0], f"{label}/0")]
        return self._add(label, kind, reflectance, alpha, weight, children, twosided=1)


def _non_negative(props: Properties, name: str, value: np.ndarray) -> np.ndarray:
    if np.any(value < 0.0):
        raise props.item(name).error(f"{name} must be non-negative")
    return value
