"""The error raised for a scene the renderer cannot read, with the place it comes from.

Every message starts with ``file:line`` (the line of the XML element, the OBJ / PLY line,
or the byte offset of a binary PLY), names the element, says what is wrong and, where it
helps, what is supported instead.
"""

from __future__ import annotations

import os


class SceneError(ValueError):
    """A scene file (XML, OBJ or PLY) that is malformed or outside the supported subset.

    Parameters
    ----------
    message:
        What is wrong.
    path:
        The file, or a label such as ``"<string>"``.
    line:
        1-based line number in ``path``, or ``None`` when no line applies.
    element:
        The element or record involved, e.g. ``"<shape type='sphere'>"`` or ``"face 12"``.
    supported:
        What would be accepted instead, e.g. ``"obj, ply, rectangle, cube"``.
    """

    def __init__(
        self,
        message: str,
        path: str | os.PathLike | None = None,
        line: int | None = None,
        element: str | None = None,
        supported: str | None = None,
    ) -> None:
        self.message = message
        self.path = None if path is None else os.fspath(path)
        self.line = line
        self.element = element
        self.supported = supported
        super().__init__(self._format())

    def _format(self) -> str:
        where = self.path or "<scene>"
        if self.line is not None:
            where = f"{where}:{self.line}"
        text = f"{where}: "
        if self.element:
            text += f"{self.element}: "
        text += self.message
        if self.supported:
            text += f" (supported: {self.supported})"
        return text
