"""A Mitsuba XML file as a tree of elements that remember their line, and typed properties.

Parsing uses expat directly so that every element carries the line it starts on
(``CurrentLineNumber`` at its start tag); all later errors can then name ``file:line``.
:class:`Properties` reads the named property children of one object element (``<float
name=... value=...>`` and friends) with type checks, and reports any property the caller
did not ask for, so that a misspelt or unsupported parameter is an error, never ignored.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from xml.parsers import expat

import numpy as np

from .errors import SceneError

# Property tags that carry one named value; everything else is an object or a reference.
PROPERTY_TAGS = ("float", "integer", "boolean", "string", "rgb", "point", "vector", "transform")

_SEPARATORS = re.compile(r"[,\s]+")


@dataclass
class Element:
    """One XML element: tag, attributes, children and where it starts."""

    tag: str
    attrs: dict[str, str]
    line: int
    path: str
    children: list[Element] = field(default_factory=list)

    def describe(self) -> str:
        """A short label for messages, e.g. ``<shape type='obj' id='bunny'>``."""
        shown = [f"{key}='{self.attrs[key]}'" for key in ("type", "name", "id") if key in self.attrs]
        return "<" + " ".join([self.tag, *shown]) + ">"

    def error(self, message: str, supported: str | None = None) -> SceneError:
        """A :class:`SceneError` located at this element."""
        return SceneError(message, self.path, self.line, self.describe(), supported)

    def attr(self, key: str) -> str:
        """A required attribute."""
        if key not in self.attrs:
            raise self.error(f"missing attribute '{key}'")
        return self.attrs[key]

    def check_attrs(self, allowed: tuple[str, ...]) -> None:
        """Refuse attributes outside ``allowed``."""
        for key in self.attrs:
            if key not in allowed:
                raise self.error(f"unknown attribute '{key}'", ", ".join(allowed) or "none")


def parse_xml(text: str | bytes, path: str) -> Element:
    """Parse XML text into an :class:`Element` tree; syntax errors name ``path:line``."""
    parser = expat.ParserCreate()
    stack: list[Element] = []
    root: list[Element] = []

    def start(tag: str, attrs: dict[str, str]) -> None:
        element = Element(tag, dict(attrs), parser.CurrentLineNumber, path)
        if stack:
            stack[-1].children.append(element)
        else:
            root.append(element)
        stack.append(element)

    def end(tag: str) -> None:
        stack.pop()

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    try:
        parser.Parse(text, True)
    except expat.ExpatError as exc:
        raise SceneError(f"malformed XML: {expat.ErrorString(exc.code)}", path, exc.lineno) from None
    return root[0]


def parse_floats(element: Element, key: str, count: tuple[int, ...] | None = None) -> np.ndarray:
    """The numbers of attribute ``key``, separated by commas and/or spaces, all finite.

    ``count`` lists the accepted lengths; a malformed or non-finite number is an error
    naming the element's line.
    """
    text = element.attr(key).strip()
    words = [word for word in _SEPARATORS.split(text) if word]
    values = []
    for word in words:
        try:
            value = float(word)
        except ValueError:
            raise element.error(f"malformed number '{word}' in attribute {key}='{text}'") from None
        if not math.isfinite(value):
            raise element.error(f"non-finite number '{word}' in attribute {key}='{text}'")
        values.append(value)
    if count is not None and len(values) not in count:
        expected = " or ".join(str(n) for n in count)
        raise element.error(f"attribute {key}='{text}' has {len(values)} numbers, expected {expected}")
    return np.array(values, dtype=np.float64)


def parse_float(element: Element, key: str) -> float:
    """One finite number from attribute ``key``."""
    return float(parse_floats(element, key, (1,))[0])


class Properties:
    """The named property children of one object element, read with type checks.

    Each getter marks its name as used; :meth:`finish` then refuses any property that
    no getter asked for, listing the supported ones.
    """

    def __init__(self, element: Element) -> None:
        self.element = element
        self._items: dict[str, Element] = {}
        self._asked: list[str] = []
        for child in element.children:
            if child.tag not in PROPERTY_TAGS:
                continue
            child.check_attrs(_PROPERTY_ATTRS.get(child.tag, ("name", "value")))
            name = child.attr("name")
            if name in self._items:
                first = self._items[name].line
                raise child.error(f"property '{name}' given twice (first on line {first})")
            self._items[name] = child

    def _get(self, name: str, tags: tuple[str, ...]) -> Element | None:
        self._asked.append(name)
        child = self._items.get(name)
        if child is not None and child.tag not in tags:
            raise child.error(f"property '{name}' must be a {' or '.join('<' + t + '>' for t in tags)}")
        return child

    def float(self, name: str, default: float | None = None) -> float:
        """A ``<float>`` (an ``<integer>`` is accepted too)."""
        child = self._get(name, ("float", "integer"))
        if child is None:
            return self._default(name, default)
        return parse_float(child, "value")

    def integer(self, name: str, default: int | None = None) -> int:
        """An ``<integer>``."""
        child = self._get(name, ("integer",))
        if child is None:
            return self._default(name, default)
        text = child.attr("value").strip()
        try:
            return int(text)
        except ValueError:
            raise child.error(f"malformed integer '{text}'") from None

    def boolean(self, name: str, default: bool | None = None) -> bool:
        """A ``<boolean>`` with value ``true`` or ``false``."""
        child = self._get(name, ("boolean",))
        if child is None:
            return self._default(name, default)
        text = child.attr("value").strip().lower()
        if text not in ("true", "false"):
            raise child.error(f"malformed boolean '{text}'", "true, false")
        return text == "true"

    def string(self, name: str, default: str | None = None) -> str:
        """A ``<string>``."""
        child = self._get(name, ("string",))
        if child is None:
            return self._default(name, default)
        return child.attr("value")

    def rgb(self, name: str, default: tuple[float, float, float] | None = None) -> np.ndarray:
        """An ``<rgb>`` of 3 numbers (or 1, repeated); a ``<float>`` means a grey."""
        child = self._get(name, ("rgb", "float"))
        if child is None:
            return np.array(self._default(name, default), dtype=np.float64)
        values = parse_floats(child, "value", (1,) if child.tag == "float" else (1, 3))
        return np.repeat(values, 3) if values.size == 1 else values

    def transform(self, name: str) -> Element | None:
        """The ``<transform>`` element of that name (see ``transforms.parse_transform``)."""
        return self._get(name, ("transform",))

    def item(self, name: str) -> Element:
        """The element to blame for property ``name``: its own element, else the object's."""
        return self._items.get(name, self.element)

    def _default(self, name: str, default):
        if default is None:
            raise self.element.error(f"missing property '{name}'")
        return default

    def finish(self) -> None:
        """Refuse every property that was given but never read."""
        for name, child in self._items.items():
            if name not in self._asked:
                supported = ", ".join(dict.fromkeys(self._asked)) or "none"
                raise child.error(f"unsupported parameter '{name}' for {self.element.describe()}", supported)


_PROPERTY_ATTRS = {"transform": ("name",)}
