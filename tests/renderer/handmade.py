"""Scenes built by hand from the data contract (independent of the XML loader).

The transforms follow the conventions of docs/conventions.md: operations listed first act
first, rotations are right-handed in degrees, normals transform by the inverse transpose.
"""

from __future__ import annotations

import math

import numpy as np

from renderer.scene.model import BLEND, CONDUCTOR, DIFFUSE, ROUGH_CONDUCTOR, Camera, Emitters, Materials, Mesh, Scene


def scale(x, y, z):
    return np.diag([x, y, z, 1.0])


def translate(x, y, z):
    m = np.eye(4)
    m[:3, 3] = (x, y, z)
    return m


def rotate(axis, degrees):
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    c, s = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    m = np.eye(4)
    m[:3, :3] = c * np.eye(3) + s * k + (1 - c) * np.outer(a, a)
    return m


def chain(*ops):
    """Matrix of operations applied in the order given (first acts first)."""
    m = np.eye(4)
    for op in ops:
        m = op @ m
    return m


_RECT = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], dtype=float)


def box_quads(half=1.0, inward=False):
    """Six quads of the axis-aligned box [-half, half]^3, counter-clockwise seen from the side
    the normals point to (outward, or inward for an enclosure)."""
    quads = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            u, v = (axis + 1) % 3, (axis + 2) % 3
            corners = []
            for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                p = np.zeros(3)
                p[axis], p[u], p[v] = sign * half, a * half, b * half
                corners.append(p)
            if (sign > 0) == inward:
                corners = corners[::-1]
            quads.append(np.array(corners))
    return quads


class Builder:
    """Accumulates shapes into one mesh."""

    def __init__(self):
        self.positions, self.normals, self.triangles = [], [], []
        self.material, self.emitter, self.shape = [], [], []
        self.n_shapes = 0

    def _quad(self, corners, m, material, emitter):
        p = (m[:3, :3] @ corners.T).T + m[:3, 3]
        n = np.cross(p[1] - p[0], p[2] - p[0])
        n /= np.linalg.norm(n)
        base = sum(len(x) for x in self.positions)
        self.positions.append(p)
        self.normals.append(np.repeat(n[None], 4, axis=0))
        self.triangles += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
        self.material += [material] * 2
        self.emitter += [emitter] * 2
        self.shape += [self.n_shapes] * 2

    def rectangle(self, m, material, emitter=-1):
        self._quad(_RECT, m, material, emitter)
        self.n_shapes += 1

    def cube(self, m, material, emitter=-1):
        for corners in box_quads():
            self._quad(corners, m, material, emitter)
        self.n_shapes += 1

    def mesh(self):
        return Mesh(np.concatenate(self.positions), np.concatenate(self.normals),
                    np.array(self.triangles, dtype=np.int32), np.array(self.material, dtype=np.int32),
                    np.array(self.emitter, dtype=np.int32), np.array(self.shape, dtype=np.int32))


def materials(rows):
    """Materials from (kind, reflectance, alpha, weight, children, twosided) rows."""
    return Materials(np.array([r[0] for r in rows], dtype=np.int32), np.array([r[1] for r in rows], dtype=float),
                     np.array([r[2] for r in rows], dtype=float), np.array([r[3] for r in rows], dtype=float),
                     np.array([r[4] for r in rows], dtype=np.int32), np.array([r[5] for r in rows], dtype=np.int32))


def diffuse(rgb, twosided=0):
    return (DIFFUSE, rgb, 0.0, 0.0, (-1, -1), twosided)


def conductor(rgb, twosided=0):
    return (CONDUCTOR, rgb, 0.0, 0.0, (-1, -1), twosided)


def rough(rgb, alpha, twosided=0):
    return (ROUGH_CONDUCTOR, rgb, alpha, 0.0, (-1, -1), twosided)


def blend(first, second, weight, twosided=0):
    return (BLEND, (0.0, 0.0, 0.0), 0.0, weight, (first, second), twosided)


def lookat_camera(origin, target, up, fov_degrees, width, height):
    origin, target, up = (np.asarray(x, dtype=float) for x in (origin, target, up))
    d = target - origin
    d /= np.linalg.norm(d)
    left = np.cross(up, d)
    left /= np.linalg.norm(left)
    return Camera(origin, left, np.cross(d, left), d, math.radians(fov_degrees), width, height, 0.01)


def cornell_box(width=64, height=64, white=(0.885809, 0.698859, 0.666422), max_depth=-1):
    """The cornell-box scene of /work/shared/scenes, built by hand."""
    b = Builder()
    mats = materials([diffuse(white), diffuse((0.105421, 0.37798, 0.076425)),
                      diffuse((0.570068, 0.0430135, 0.0443706))])
    b.rectangle(chain(scale(0.23, 0.19, 0.19), rotate((1, 0, 0), 90), translate(0, 0.99, 0.01)), 0, 0)
    b.rectangle(chain(rotate((1, 0, 0), -90), translate(0, -1, 0)), 0)
    b.rectangle(chain(rotate((1, 0, 0), 90), translate(0, 1, 0)), 0)
    b.rectangle(chain(translate(0, 0, -1)), 0)
    b.rectangle(chain(rotate((0, 1, 0), -90), translate(1, 0, 0)), 1)
    b.rectangle(chain(rotate((0, 1, 0), 90), translate(-1, 0, 0)), 2)
    b.cube(chain(scale(0.3, 0.3, 0.3), rotate((0, 1, 0), -17), translate(0.335, -0.7, 0.38)), 0)
    b.cube(chain(scale(0.3, 0.61, 0.3), rotate((0, 1, 0), 18.25), translate(-0.33, -0.4, -0.28)), 0)
    cam = lookat_camera((0, 0, 3.9), (0, 0, 0), (0, 1, 0), 39.3077, width, height)
    return Scene(b.mesh(), mats, Emitters(np.array([[18.387, 13.9873, 6.75357]])), cam, max_depth, 5,
                 "handmade-cornell-box", ("white", "green", "red"), tuple(f"shape{i}" for i in range(8)))


def furnace(albedo=0.5, radiance=1.0, width=8, height=8, material=None):
    """Inside a closed cube whose walls all emit ``radiance`` and reflect with ``albedo``.

    The cube's faces point inwards (a cube scaled by -1 flips each face), so every wall is
    seen from its front. Radiance everywhere: radiance / (1 - albedo) for diffuse walls.
    """
    b = Builder()
    row = material if material is not None else diffuse((albedo,) * 3)
    mats = materials([row])
    # inward-facing cube: mirror the outward cube's winding by swapping two axes' order
    m = np.diag([1.0, -1.0, 1.0, 1.0])
    b.cube(m, 0, 0)
    cam = lookat_camera((0.1, 0.2, 0.3), (0.5, -0.3, -1.0), (0, 1, 0), 60.0, width, height)
    return Scene(b.mesh(), mats, Emitters(np.array([[radiance] * 3])), cam, -1, 5, "furnace", ("wall",), ("box",))
