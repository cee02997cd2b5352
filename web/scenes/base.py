"""What every rig scene shares: node states, colour maps, magnification, drawing helpers.

Conventions (all rigs):

- World frame of the 3D view: z up, metres, true scale; a rig whose own axis points elsewhere
  (the balls rig's z points down) is turned into this frame by its scene.
- Orientations are unit quaternions ``wxyz`` in the world frame (viser's convention:
  ``p_world = R p_local``); rotation vectors are in rad.
- Everything here is a pure function of a sample: the viser part (``apply_nodes``) only copies
  the result onto the handles, so scenes are unit-tested without a browser.
- Magnification: a displacement from the setpoint (and a rotation from the setpoint attitude)
  is drawn ``magnification`` times larger, but never further than a per-rig visible range
  (``magnify_offset``): a x50 view of a 10 mm error does not throw the body off the screen.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

Vec3 = tuple[float, float, float]
"""A point or vector in the world frame, m (or N for a force)."""
Quat = tuple[float, float, float, float]
"""A unit quaternion w, x, y, z."""
Rgb = tuple[int, int, int]
"""A colour, 0-255 per channel."""
Segments = tuple[tuple[Vec3, Vec3], ...]
"""Line segments or arrows: (start, end) pairs in the node's frame, m."""
Camera = tuple[Vec3, Vec3]
"""(camera position, look-at point) in the world frame, m."""



# ------------------------------------------------------------------------------------ contract
@runtime_checkable
class RigScene(Protocol):
    """What the dashboard needs from a rig's scene.

    The dashboard builds the scene once per rig (``build``), sets the first of ``cameras()``
    as the initial view, offers ``magnifications`` (first = default) and the camera presets
    in its panel, and at ~30 Hz calls ``apply`` inside ``server.atomic()`` with the latest
    sample, then shows ``caption`` in the panel (not as a 3D label that would cover the rig).
    """

    magnifications: tuple[float, ...]
    """Display factors offered for displacements about the setpoint (first = default)."""

    def build(self, scene_api: Any) -> dict[str, Any]:
        """Create all nodes on ``scene_api`` (a ``viser.SceneApi``); return their handles by
        node name."""
        ...

    def cameras(self) -> dict[str, Camera]:
        """Named camera presets, ``name -> (position, look_at)`` in the world frame, m; the
        first is the default view."""
        ...

    def apply(self, handles: dict[str, Any], channels: Mapping[str, float], params: Mapping[str, float], magnification: float) -> None:
        """Move the nodes to one sample: ``channels`` by channel name (SI; NaN or missing for
        absent channels), ``params`` the rig's ``params.*`` settings without the prefix."""
        ...

    def caption(self, channels: Mapping[str, float], magnification: float) -> str:
        """A short text for the panel: the gaps (mm), the magnification and any clamping."""
        ...


# ---------------------------------------------------------------------------------- node states
@dataclass(frozen=True)
class NodeState:
    """What one scene node shows for one sample; ``None`` leaves that property as it is.

    Attributes:
        position: position in the world frame (or the parent node's frame), m.
        visible: whether the node is drawn (a hidden node gets no other update).
        color: mesh colour, 0-255.
        wxyz: orientation, unit quaternion in the world (or parent) frame.
        points: line segments or arrows (start, end) in the node's own frame, m; empty hides
            the node.
        text: a label's text.
    """

    position: Vec3 | None = None
    visible: bool = True
    color: Rgb | None = None
    wxyz: Quat | None = None
    points: Segments | None = None
    text: str | None = None


def apply_nodes(handles: Mapping[str, Any], nodes: Mapping[str, NodeState], applied: dict[str, NodeState] | None = None) -> None:
    """Copy node states onto viser handles (call inside ``server.atomic()``).

    Only what a state sets is assigned, and viser's setters send only values that changed, so
    a still scene costs no traffic. ``applied`` (the states applied last time to these
    handles, updated in place) skips unchanged nodes before viser's own checks: at 30 Hz
    those cost the twin's process more than the rest of a frame.
    """
    for name, node in nodes.items():
        if applied is not None:
            if applied.get(name) == node:
                continue
            applied[name] = node
        handle = handles[name]
        if not node.visible or (node.points is not None and not node.points):
            handle.visible = False
            continue
        if node.position is not None:
            handle.position = node.position
        if node.wxyz is not None:
            handle.wxyz = node.wxyz
        if node.color is not None:
            handle.color = node.color
        if node.points is not None:
            handle.points = np.asarray(node.points, dtype=np.float32).reshape(-1, 2, 3)
        if node.text is not None:
            handle.text = node.text
        handle.visible = True


def finite(channels: Mapping[str, float | None], name: str) -> float | None:
    """A channel's value, or None when it is missing or not finite (an absent body)."""
    value = channels.get(name)
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


# ---------------------------------------------------------------------------------- colour maps
def current_color(current_a: float, limit_a: float) -> Rgb:
    """One-sided map for a unipolar amplifier: blue at 0 A through to red at ``limit_a`` (A),
    saturating beyond."""
    x = float(np.clip(current_a / limit_a if limit_a > 0 else 0.0, 0.0, 1.0))
    return int(40 + 215 * x), int(80 * (1 - abs(2 * x - 1))), int(255 * (1 - x))


SIGNED_NEGATIVE: Rgb = (40, 90, 230)
SIGNED_ZERO: Rgb = (150, 150, 150)
SIGNED_POSITIVE: Rgb = (225, 40, 40)


def signed_current_color(current_a: float, limit_a: float) -> Rgb:
    """Two-sided map for currents that change sign: blue at ``-limit_a``, grey at 0 A, red at
    ``+limit_a`` (A), saturating beyond."""
    x = float(np.clip(current_a / limit_a if limit_a > 0 else 0.0, -1.0, 1.0))
    end = SIGNED_POSITIVE if x >= 0 else SIGNED_NEGATIVE
    return tuple(int(round(z + abs(x) * (e - z))) for z, e in zip(SIGNED_ZERO, end))  # type: ignore[return-value]


# --------------------------------------------------------------------------------- quaternions
def quat_multiply(a: Sequence[float], b: Sequence[float]) -> Quat:
    """The rotation ``a`` after ``b`` (Hamilton product, wxyz)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_conjugate(q: Sequence[float]) -> Quat:
    """The inverse rotation of a unit quaternion."""
    return (q[0], -q[1], -q[2], -q[3])


def quat_from_rotvec(rotvec_rad: Sequence[float]) -> Quat:
    """Unit quaternion of a rotation vector (axis times angle, rad). For small angles the
    rotation vector's components are the roll, pitch and yaw angles."""
    v = np.asarray(rotvec_rad, dtype=float)
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        w, xyz = 1.0, v / 2.0
    else:
        w, xyz = math.cos(angle / 2.0), v / angle * math.sin(angle / 2.0)
    q = np.array([w, *xyz])
    q /= np.linalg.norm(q)
    return float(q[0]), float(q[1]), float(q[2]), float(q[3])


def rotvec_from_quat(q: Sequence[float]) -> Vec3:
    """Rotation vector (rad) of a unit quaternion, the short way round (angle <= pi)."""
    w, x, y, z = (float(c) for c in q)
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return 2.0 * x, 2.0 * y, 2.0 * z
    angle = 2.0 * math.atan2(s, w)
    return angle * x / s, angle * y / s, angle * z / s


# -------------------------------------------------------------------------------- magnification
def magnify_offset(offset: float | Sequence[float], magnification: float, limit: float | Sequence[float]) -> tuple[np.ndarray, bool]:
    """A displacement (m) or rotation vector (rad) as drawn: ``magnification`` times the true
    one, scaled down (keeping its direction) to fit ``limit`` per axis, or the true offset per
    axis where that is larger (so x1 is always the truth and a body is never drawn further
    from its setpoint than both the visible range and its real place).

    Returns:
        (shown offset, clamped): ``clamped`` tells that the magnification was cut short.
    """
    d = np.asarray(offset, dtype=float)
    shown = float(magnification) * d
    bound = np.maximum(np.broadcast_to(np.asarray(limit, dtype=float), d.shape), np.abs(d))
    size = np.abs(shown)
    if not np.any(size > bound * (1.0 + 1e-12)):
        return shown, False
    with np.errstate(divide="ignore"):
        ratio = float(np.min(np.where(size > 0.0, bound / np.where(size > 0.0, size, 1.0), np.inf)))
    return shown * ratio, True


def magnify_value(value: float, setpoint: float, magnification: float, limit: float) -> tuple[float, bool]:
    """One coordinate (m or rad) as drawn, magnified about its setpoint (``magnify_offset``).

    Returns:
        (shown value, clamped).
    """
    shown, clamped = magnify_offset(value - setpoint, magnification, limit)
    return setpoint + float(shown), clamped


def magnify_position(position_m: Sequence[float], setpoint_m: Sequence[float], magnification: float, limit_m: float | Sequence[float]) -> tuple[Vec3, bool]:
    """A position (world frame, m) as drawn, magnified about its setpoint, the displacement
    fitted into ``limit_m`` (per axis, m).

    Returns:
        (shown position, clamped).
    """
    setpoint = np.asarray(setpoint_m, dtype=float)
    shown, clamped = magnify_offset(np.asarray(position_m, dtype=float) - setpoint, magnification, limit_m)
    p = setpoint + shown
    return (float(p[0]), float(p[1]), float(p[2])), clamped


def magnify_rotation(wxyz: Sequence[float], setpoint_wxyz: Sequence[float], magnification: float, limit_rad: float | Sequence[float]) -> tuple[Quat, bool]:
    """An attitude as drawn: the rotation from the setpoint attitude (world frame,
    ``q = dq * q_setpoint``) as a rotation vector, magnified (small-angle) and fitted into
    ``limit_rad`` (per axis, rad).

    Returns:
        (shown attitude, clamped).
    """
    delta = rotvec_from_quat(quat_multiply(wxyz, quat_conjugate(setpoint_wxyz)))
    shown, clamped = magnify_offset(delta, magnification, limit_rad)
    return quat_multiply(quat_from_rotvec(shown), setpoint_wxyz), clamped


def magnify_pose(
    position_m: Sequence[float], wxyz: Sequence[float], setpoint_m: Sequence[float], setpoint_wxyz: Sequence[float],
    magnification: float, limit_m: float | Sequence[float], limit_rad: float | Sequence[float],
) -> tuple[Vec3, Quat, bool]:
    """A rigid body's pose as drawn (``magnify_position`` and ``magnify_rotation``).

    Returns:
        (shown position m, shown attitude, clamped in either).
    """
    p, clamped_p = magnify_position(position_m, setpoint_m, magnification, limit_m)
    q, clamped_q = magnify_rotation(wxyz, setpoint_wxyz, magnification, limit_rad)
    return p, q, clamped_p or clamped_q


def magnification_text(magnification: float, clamped: Sequence[str] = ()) -> str:
    """``'true scale'``, or ``'offsets x50 (PM clamped to its visible range)'``."""
    if magnification == 1.0:
        return "true scale"
    text = f"offsets from setpoints x{magnification:g}"
    if clamped:
        text += f" ({', '.join(clamped)} clamped to the visible range)"
    return text


# ---------------------------------------------------------------------------- drawing helpers
def _vec(v: Sequence[float] | np.ndarray) -> Vec3:
    return float(v[0]), float(v[1]), float(v[2])


def force_arrow(anchor_m: Sequence[float], force_n: Sequence[float], scale_m_per_n: float, min_length_m: float = 0.0) -> Segments:
    """One arrow for a force: from ``anchor_m`` along ``force_n`` (N, world frame), drawn
    ``scale_m_per_n`` m per newton; no arrow when it would be shorter than ``min_length_m``
    (or is not finite)."""
    delta = [float(f) * scale_m_per_n for f in force_n]
    length = math.sqrt(sum(d * d for d in delta))
    if not math.isfinite(length) or length == 0.0 or length <= min_length_m:
        return ()
    start = _vec(anchor_m)
    return ((start, (start[0] + delta[0], start[1] + delta[1], start[2] + delta[2])),)


def ring_segments(radius_m: float, n: int = 48, normal: Sequence[float] = (0.0, 0.0, 1.0)) -> Segments:
    """A circle of ``radius_m`` about the origin, perpendicular to ``normal``, as segments."""
    axis = np.asarray(normal, dtype=float)
    axis /= np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u)
    w = np.cross(axis, u)
    angles = np.linspace(0.0, 2.0 * math.pi, n + 1)
    points = radius_m * (np.outer(np.cos(angles), u) + np.outer(np.sin(angles), w))
    return tuple((_vec(points[i]), _vec(points[i + 1])) for i in range(n))


def ruler_segments(
    start_m: Sequence[float], direction: Sequence[float], tick_direction: Sequence[float], length_m: float,
    spacing_m: float, tick_m: float, major_every: int = 10, major_tick_m: float | None = None, mid_every: int | None = 5,
) -> Segments:
    """A scale: the spine from ``start_m`` along ``direction`` over ``length_m``, a tick every
    ``spacing_m`` pointing along ``tick_direction``; every ``mid_every``-th tick 1.6 times
    and every ``major_every``-th ``major_tick_m`` long (default 2.5 times)."""
    s = np.asarray(start_m, dtype=float)
    d = np.asarray(direction, dtype=float)
    d /= np.linalg.norm(d)
    t = np.asarray(tick_direction, dtype=float)
    t /= np.linalg.norm(t)
    major = major_tick_m if major_tick_m is not None else 2.5 * tick_m
    segments = [(_vec(s), _vec(s + d * length_m))]
    for k in range(int(round(length_m / spacing_m)) + 1):
        size = major if k % major_every == 0 else (1.6 * tick_m if mid_every and k % mid_every == 0 else tick_m)
        p = s + d * k * spacing_m
        segments.append((_vec(p), _vec(p + t * size)))
    return tuple(segments)


def orbit(look_at_m: Sequence[float], distance_m: float, azimuth_rad: float, elevation_rad: float) -> Camera:
    """A camera preset: ``distance_m`` from ``look_at_m``, seen from azimuth (0: from -y,
    positive towards +x) and elevation (positive: from above)."""
    c = np.asarray(look_at_m, dtype=float)
    offset = distance_m * np.array([
        math.sin(azimuth_rad) * math.cos(elevation_rad), -math.cos(azimuth_rad) * math.cos(elevation_rad), math.sin(elevation_rad),
    ])
    return _vec(c + offset), _vec(c)

