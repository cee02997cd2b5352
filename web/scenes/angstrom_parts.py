"""Geometry helpers of the Angstrom Stage's scene (``web.scenes.angstrom``): rotation matrices as
quaternions, an element's local axes, a box's edges. Pure numpy, no viser."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from twin.rigs.angstrom import model
from web.scenes.base import Quat, Segments, Vec3


def quat_from_matrix(m: Sequence[Sequence[float]] | np.ndarray) -> Quat:
    """The unit quaternion (wxyz) of a rotation matrix (its columns: the local axes in the world)."""
    r = np.asarray(m, dtype=float)
    trace = float(np.trace(r))
    if trace > 0.0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = (0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s)
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = ((r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s)
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = ((r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = ((r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s)
    norm = math.sqrt(sum(c * c for c in q))
    return q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm


def element_axes(element: model.Element) -> np.ndarray:
    """(3, 3) an element's local axes as columns: x along the pad's 60 mm side, y across it,
    z along the normal (towards the frame). The long side is horizontal on the side faces and
    tangential about z on the top and bottom faces (a choice)."""
    n = np.asarray(element.normal, dtype=float)
    if abs(n[2]) > 0.5:
        radial = np.array([element.point_m[0], element.point_m[1], 0.0])
        radial /= np.linalg.norm(radial)
        u = np.array([-radial[1], radial[0], 0.0])  # z x radial
    else:
        u = np.array([-n[1], n[0], 0.0])  # z x n
        u /= np.linalg.norm(u)
    return np.column_stack([u, np.cross(n, u), n])


def box_edges(size: Sequence[float], centre: Sequence[float] = (0.0, 0.0, 0.0)) -> Segments:
    """The twelve edges of an axis-aligned box of ``size`` (m) about ``centre``."""
    half = 0.5 * np.asarray(size, dtype=float)
    c = np.asarray(centre, dtype=float)
    out: list[tuple[Vec3, Vec3]] = []
    for axis in range(3):
        others = [a for a in range(3) if a != axis]
        for s1 in (-1.0, 1.0):
            for s2 in (-1.0, 1.0):
                a, b = np.empty(3), np.empty(3)
                a[axis], b[axis] = -half[axis], half[axis]
                a[others[0]] = b[others[0]] = s1 * half[others[0]]
                a[others[1]] = b[others[1]] = s2 * half[others[1]]
                out.append((vec3(c + a), vec3(c + b)))
    return tuple(out)


def vec3(v: Sequence[float] | np.ndarray) -> Vec3:
    """A point or vector as a plain (x, y, z) tuple of floats."""
    return float(v[0]), float(v[1]), float(v[2])
