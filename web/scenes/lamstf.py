"""The LAMSTF rig (a magnetized cylinder over five coils in a planar array) in 3D.

Rig frame (``twin/rigs/lamstf/``, paper Fig. 1): z up, metres, origin at the suspension
point, x along the cylinder at rest. That is already the view's world frame: nothing is turned.

What is drawn, and from what (Table A1 for every size, ``LamstfParams``):

- the five electromagnets: coil k at the angle (k - 1) 72 degrees about z on the 0.1375 m
  location circle (coil 1 on +x), each a winding (outer radius 0.0825 m, height 0.105 m)
  coloured by its current with the two-sided map (blue negative, grey 0 A, red positive; full
  colour at ``params.current_limit_a``), its iron core (radius 0.038 m) standing 1 mm proud of
  the winding's top (coplanar tops would z-fight) and a dark ring at the winding's inner radius
  (0.0475 m); a label beside each coil gives its number and current. Assumed: the suspension
  height (0.1 m) is measured from the coils' top faces, so those are at world z = -0.1 m.
  Table A1's radii make neighbouring windings overlap: the centres are 2 x 0.1375 sin 36 deg
  = 0.1616 m apart, less than two outer radii (0.165 m). They are drawn as printed, and cut
  into each other by 3.4 mm;
- the coils stand on a base plate, with a ground grid under it;
- the suspended element: a cylinder of the core's diameter (8.509 mm) and length (50.8 mm) with
  its axis along u = (cos ty cos tz, cos ty sin tz, -sin ty) (``twin.rigs.lamstf.model.axis_of``), its
  attitude R_z(theta_z) R_y(theta_y) (roll is neither a state nor visible on an axisymmetric
  body). The core is magnetized along +u: a red cap on the N end and a short arrow beyond it
  mark the direction;
- the setpoint pose as a thin green outline (three rings and four generatrices, 1.3 times the
  core's radius), not as a coincident translucent cylinder (that z-fights with the element);
- the non-magnetic support the element rests on when it is not levitated (its centre at
  ``SUPPORT_Z_M`` = -0.8 mm): a cradle plate on a post that rises between the coils;
- the five shadow sensors' beams (the twin's layout, ``twin.rigs.lamstf``): sensors 1 and 2
  (vertical, at x = +-``SENSOR_ARM_M``) as lines along y at the height they read, 3 and 4
  (horizontal, same stations) as lines along z at the y they read, 5 (axial) as a line along z
  at the end face it reads, ``AXIAL_ARM_M`` plus its reading. Drawn amber, or red while that
  sensor's fault bit is set (its reading is held);
- a 20 mm ruler (true scale, 1 mm ticks) beside the element's -x end.

Magnification: the element's displacement from its setpoint (x, y, z) and its pitch and yaw
from their setpoints are drawn ``magnification`` times larger, each within its visible range
(``VISIBLE_RANGE_M``, ``VISIBLE_ANGLE_RAD``; ``base.magnify_offset``), the attitude rebuilt
from the magnified angles so that the drawn axis is exactly ``axis_of`` of them. The support is
drawn where its resting element would be drawn (the same magnification of z), so that an element
at rest is drawn on it. A beam is drawn at the reading the drawn pose would give, plus that
sensor's own error (its reading minus the exact reading of the true pose: noise, or a held
value) magnified alike: at x1 it is the reading itself, and magnified it stays on the element.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from twin.rigs.lamstf import AXIAL_ARM_M, FAULT_ELEMENT_LOST, SENSOR_ARM_M, SUPPORT_Z_M, sensor_readings
from twin.rigs.lamstf.model import LamstfParams
from web.scenes.base import (
    Camera,
    NodeState,
    Quat,
    Segments,
    Vec3,
    apply_nodes,
    finite,
    magnification_text,
    magnify_offset,
    magnify_position,
    magnify_value,
    orbit,
    quat_from_rotvec,
    quat_multiply,
    ring_segments,
    ruler_segments,
    signed_current_color,
)

MM = 1e-3
N_COILS = 5
POSE_AXES = ("theta_y", "theta_z", "x", "y", "z")
"""The pose's order, as the rig's (``twin.rigs.lamstf.model.AXES``): pitch, yaw (rad), x, y, z (m)."""
ALARM_ON_SUPPORT = 2
"""``alarm`` bit: the element rests on its support (``twin.rigs.lamstf.ALARMS``)."""
DEFAULT_CURRENT_LIMIT_A = 30.0
"""``params.current_limit_a``'s default: the colour scale's full range when no setting is known."""

_X_FROM_Z: Quat = quat_from_rotvec((0.0, 0.5 * math.pi, 0.0))
"""Turns a viser cylinder (its axis along local z) onto local x."""


def element_attitude(theta_y: float, theta_z: float) -> Quat:
    """The element's attitude R_z(theta_z) R_y(theta_y) (rad): it takes the body axis x-bar to
    u = (cos ty cos tz, cos ty sin tz, -sin ty), the rig's ``axis_of``."""
    return quat_multiply(quat_from_rotvec((0.0, 0.0, theta_z)), quat_from_rotvec((0.0, theta_y, 0.0)))


def readings_of(pose: Sequence[float]) -> np.ndarray:
    """The five shadow sensors' exact readings (m) of a pose (theta_y, theta_z, x, y, z): the
    rig's own ``sensor_readings``."""
    out = np.empty(5)
    sensor_readings(np.asarray(pose, dtype=float), out)
    return out


def _signed(value: float, digits: int) -> str:
    """``value`` with its sign and ``digits`` decimals; no "-0.0" for what rounds to zero."""
    return f"{round(value, digits) + 0.0:+.{digits}f}"


@dataclass(frozen=True)
class LamstfShown:
    """Where the element is drawn for one sample (world frame; None: absent).

    Attributes:
        pose: the true pose (theta_y, theta_z rad; x, y, z m), None without one.
        setpoint: the setpoint pose, None when any of its channels is absent.
        position_m: the element's centre as drawn.
        angles_rad: pitch and yaw as drawn.
        wxyz: the attitude as drawn.
        beams_m: the five sensor beams' drawn readings, m (None without a pose).
        support_z_m: the height the support's resting element is drawn at, m.
        clamped: which magnified offsets were cut to the visible range ("position", "attitude").
    """

    pose: tuple[float, ...] | None
    setpoint: tuple[float, ...] | None
    position_m: Vec3 | None
    angles_rad: tuple[float, float] | None
    wxyz: Quat | None
    beams_m: tuple[float, ...] | None
    support_z_m: float
    clamped: tuple[str, ...]


class LamstfScene:
    """The LAMSTF rig's scene (``web.scenes.base.RigScene``)."""

    magnifications: tuple[float, ...] = (1.0, 10.0, 100.0, 1000.0)
    """Display factors for the offsets from the setpoints: the element rests 0.8 mm low and steps
    by up to 0.5 mm (x1, x10), its jitter is a few um and 10 urad (x100, x1000)."""
    VISIBLE_RANGE_M = 8.0 * MM
    """A magnified displacement is drawn at most this far from the setpoint per axis, m (or at its
    true place when that is further): about two core diameters, the element stays in the
    close-up and the resting drop of 0.8 mm is drawn in full at x10."""
    VISIBLE_ANGLE_RAD = 0.2
    """A magnified pitch or yaw is drawn at most this far from its setpoint, rad: the ends move by
    up to 5 mm."""

    # Drawing choices, m (world frame); the sizes of the rig are Table A1's.
    CORE_PROUD_M = 1.0 * MM  # the iron core's top above the winding's (no coplanar faces)
    BASE_THICKNESS_M = 15.0 * MM
    BASE_MARGIN_M = 15.0 * MM  # the base plate beyond the coils' outer edge
    LABEL_GAP_M = 12.0 * MM  # coil labels beyond the coil's outer edge
    CAP_LENGTH_M = 8.0 * MM  # the N-pole cap on the element's +u end
    CAP_PROUD_M = 0.1 * MM  # the cap's radius and end beyond the body's (no coplanar faces)
    MOMENT_ARROW_M = (1.0 * MM, 9.0 * MM)  # the magnetization arrow beyond the N end
    GHOST_FACTOR = 1.3  # setpoint outline radius / core radius
    CRADLE_SIZE_M = (30.0 * MM, 10.0 * MM, 3.0 * MM)  # along x, y, z
    POST_RADIUS_M = 4.0 * MM
    BEAM_HALF_LENGTH_M = 15.0 * MM  # beyond the visible range plus the core's radius
    RULER_X_GAP_M = 10.0 * MM  # the ruler beyond the element's -x end
    RULER_HALF_M = 10.0 * MM

    COLORS = {
        "core": (110, 110, 118), "ring": (55, 55, 60), "base": (96, 100, 110), "element": (178, 178, 188),
        "north": (205, 45, 45), "ghost": (30, 170, 70), "support": (185, 165, 125), "beam": (245, 165, 0),
        "lost": (230, 0, 0), "ruler": (60, 60, 60),
    }

    def __init__(self, params: LamstfParams | None = None) -> None:
        self.p = params or LamstfParams()
        p = self.p
        self._applied: dict[str, NodeState] = {}
        self._applied_to: object = None  # the handles ``_applied`` describes
        self.coil_top_z_m = -p.suspension_height_m
        """World z of the coils' top faces, m (the suspension height measured from them)."""
        self.coil_bottom_z_m = self.coil_top_z_m - p.coil_height_m
        self.core_radius_m = 0.5 * p.core_diameter_m
        """The suspended element's radius, m."""

    # ------------------------------------------------------------------------- geometry
    def coil_centre(self, k: int) -> Vec3:
        """Coil k's (1..5) axis at the coils' top face, world frame, m."""
        angle = math.radians(72.0 * (k - 1))
        r = self.p.coil_location_radius_m
        return r * math.cos(angle), r * math.sin(angle), self.coil_top_z_m

    def support_top_z_m(self, element_z_m: float) -> float:
        """The cradle's top for a resting element whose centre is at ``element_z_m``."""
        return element_z_m - self.core_radius_m

    def ghost_segments(self) -> Segments:
        """The setpoint outline in the element's frame (axis along local x)."""
        radius, half = self.GHOST_FACTOR * self.core_radius_m, 0.5 * self.p.core_length_m
        segments: list[tuple[Vec3, Vec3]] = []
        for x in (-half, 0.0, half):
            for a, b in ring_segments(radius, 32, normal=(1.0, 0.0, 0.0)):
                segments.append(((a[0] + x, a[1], a[2]), (b[0] + x, b[1], b[2])))
        for k in range(4):
            angle = 0.5 * math.pi * k
            y, z = radius * math.cos(angle), radius * math.sin(angle)
            segments.append(((-half, y, z), (half, y, z)))
        return tuple(segments)

    def beam_segments(self, beams_m: Sequence[float], sensors: Sequence[int]) -> Segments:
        """Beams of the given sensors (1..5) at their drawn readings, world frame."""
        a, w = SENSOR_ARM_M, self.BEAM_HALF_LENGTH_M
        s = beams_m
        lines: dict[int, tuple[Vec3, Vec3]] = {
            1: ((a, -w, s[0]), (a, w, s[0])),  # vertical, front: reads z at x = +a
            2: ((-a, -w, s[1]), (-a, w, s[1])),  # vertical, rear
            3: ((a, s[2], -w), (a, s[2], w)),  # horizontal, front: reads y at x = +a
            4: ((-a, s[3], -w), (-a, s[3], w)),  # horizontal, rear
            5: ((AXIAL_ARM_M + s[4], 0.0, -w), (AXIAL_ARM_M + s[4], 0.0, w)),  # axial: the end face
        }
        return tuple(lines[k] for k in sensors)

    # ------------------------------------------------------------------------- pure part
    def shown(self, channels: Mapping[str, float | None], magnification: float) -> LamstfShown:
        """Where the element, its beams and its support are drawn for one sample."""
        values = [finite(channels, f"{'angle' if a.startswith('theta') else 'position'}/{a}") for a in POSE_AXES]
        setpoints = [finite(channels, f"setpoint/{a}") for a in POSE_AXES]
        setpoint = tuple(setpoints) if all(v is not None for v in setpoints) else None
        sp_z = setpoints[4] if setpoints[4] is not None else 0.0
        support_z, _ = magnify_value(SUPPORT_Z_M, sp_z, magnification, self.VISIBLE_RANGE_M)
        if any(v is None for v in values):
            return LamstfShown(None, setpoint, None, None, None, None, support_z, ())
        pose = tuple(float(v) for v in values)  # type: ignore[arg-type]
        # An axis without a setpoint is drawn as it is (no offset to magnify).
        about = np.array([sp if sp is not None else v for sp, v in zip(setpoints, pose)])
        clamped: list[str] = []
        position, cut = magnify_position(pose[2:], about[2:], magnification, self.VISIBLE_RANGE_M)
        if cut:
            clamped.append("position")
        tilt, cut = magnify_offset(np.subtract(pose[:2], about[:2]), magnification, self.VISIBLE_ANGLE_RAD)
        if cut:
            clamped.append("attitude")
        angles = (float(about[0] + tilt[0]), float(about[1] + tilt[1]))
        drawn = np.array([*angles, *position])
        exact = readings_of(pose)
        measured = np.array([v if (v := finite(channels, f"measured/s{k}")) is not None else exact[k - 1] for k in range(1, 6)])
        error, _ = magnify_offset(measured - exact, magnification, self.VISIBLE_RANGE_M)
        beams = readings_of(drawn) + error
        return LamstfShown(
            pose, setpoint, position, angles, element_attitude(*angles), tuple(float(b) for b in beams), support_z, tuple(clamped),
        )

    def nodes(self, channels: Mapping[str, float | None], params: Mapping[str, float], magnification: float = 1.0) -> dict[str, NodeState]:
        """Every moving node's state for one sample (``params``: the rig's ``params.*``)."""
        shown = self.shown(channels, magnification)
        limit = params.get("current_limit_a", DEFAULT_CURRENT_LIMIT_A)
        limit = float(limit) if limit is not None and math.isfinite(limit) and limit > 0 else DEFAULT_CURRENT_LIMIT_A
        out: dict[str, NodeState] = {}
        for k in range(1, N_COILS + 1):
            current = finite(channels, f"current/coil{k}")
            out[f"/rig/coils/coil{k}"] = NodeState(color=signed_current_color(current or 0.0, limit))
            out[f"/rig/coils/coil{k}/label"] = NodeState(text=f"coil {k}" if current is None else f"coil {k}: {current:+.1f} A")
        if shown.position_m is None or shown.wxyz is None:
            out["/rig/element"] = NodeState(visible=False)
        else:
            out["/rig/element"] = NodeState(position=shown.position_m, wxyz=shown.wxyz)
        if shown.setpoint is None:
            out["/rig/ghost"] = NodeState(visible=False)
        else:
            sp = shown.setpoint
            out["/rig/ghost"] = NodeState(position=(sp[2], sp[3], sp[4]), wxyz=element_attitude(sp[0], sp[1]))
        out["/rig/support"] = NodeState(position=(0.0, 0.0, self.support_top_z_m(shown.support_z_m) - 0.5 * self.CRADLE_SIZE_M[2]))
        fault = finite(channels, "fault")
        word = int(fault) if fault is not None else 0
        lost = [k for k in range(1, 6) if word & (1 << (k - 1))]
        ok = [k for k in range(1, 6) if k not in lost]
        beams = shown.beams_m
        out["/rig/sensors/beams"] = NodeState(points=self.beam_segments(beams, ok) if beams is not None else ())
        out["/rig/sensors/lost"] = NodeState(points=self.beam_segments(beams, lost) if beams is not None else ())
        return out

    def caption(self, channels: Mapping[str, float], magnification: float) -> str:
        """Offsets from the setpoint (z in um or mm, pitch and yaw in mrad), the element's state,
        magnification and clamping: one short line."""
        parts = []
        z, ty, tz = finite(channels, "position/z"), finite(channels, "angle/theta_y"), finite(channels, "angle/theta_z")
        sp_z, sp_ty, sp_tz = finite(channels, "setpoint/z"), finite(channels, "setpoint/theta_y"), finite(channels, "setpoint/theta_z")
        offsets = []
        if z is not None:
            dz = z - (sp_z or 0.0)
            offsets.append(f"z {_signed(dz * 1e6, 1)} µm" if abs(dz) < 1e-3 else f"z {_signed(dz * 1e3, 3)} mm")
        if ty is not None:
            offsets.append(f"pitch {_signed((ty - (sp_ty or 0.0)) * 1e3, 3)} mrad")
        if tz is not None:
            offsets.append(f"yaw {_signed((tz - (sp_tz or 0.0)) * 1e3, 3)} mrad")
        if offsets:
            with_setpoint = sp_z is not None or sp_ty is not None or sp_tz is not None
            parts.append(("from setpoint: " if with_setpoint else "") + ", ".join(offsets))
        else:
            parts.append("no element")
        fault, alarm = finite(channels, "fault"), finite(channels, "alarm")
        word = int(fault) if fault is not None else 0
        if word & FAULT_ELEMENT_LOST:
            parts.append("element lost")
        elif alarm is not None and int(alarm) & ALARM_ON_SUPPORT:
            parts.append("on its support")
        lost = [str(k) for k in range(1, 6) if word & (1 << (k - 1))]
        if lost:
            parts.append(f"sensor{'s' if len(lost) > 1 else ''} {', '.join(lost)} lost")
        parts.append(magnification_text(magnification, self.shown(channels, magnification).clamped))
        return " | ".join(parts)

    def cameras(self) -> dict[str, Camera]:
        """Presets (position, look-at), m: the first (the default view) frames the levitated
        element obliquely from the front (-y), the coils' tops below it; "array" the whole array.
        Sized for viser's 75 degree field of view (from 0.6 m the element was a speck)."""
        deg = math.pi / 180.0
        return {
            "front": orbit((0.0, 0.0, -0.015), 0.26, -30 * deg, 25 * deg),  # the element, the coils' tops below
            "array": orbit((0.0, 0.0, -0.13), 0.6, -30 * deg, 28 * deg),  # oblique, the whole array
            "side": orbit((0.0, 0.0, -0.105), 0.55, 0.0, 2 * deg),  # the x-z plane, from -y
            "top": orbit((0.0, 0.0, -0.1), 0.62, 0.0, 85 * deg),  # nearly plan: x right, y up the screen
            "close-up": orbit((-0.012, 0.0, -0.002), 0.11, -30 * deg, 18 * deg),  # the element, its beams and the ruler
        }

    # ------------------------------------------------------------------------- viser part
    def build(self, scene_api: Any) -> dict[str, Any]:
        """Create the nodes; return their handles by name."""
        p, s, c = self.p, scene_api, self.COLORS
        h: dict[str, Any] = {}
        base_radius = p.coil_location_radius_m + p.coil_outer_radius_m + self.BASE_MARGIN_M
        base_bottom = self.coil_bottom_z_m - self.BASE_THICKNESS_M
        h["/ground"] = s.add_grid(
            "/ground", width=0.6, height=0.6, cell_size=0.01, section_size=0.1, plane_color=(246, 246, 244), plane_opacity=1.0,
            cell_color=(215, 215, 215), section_color=(170, 170, 170), position=(0.0, 0.0, base_bottom - 1.0 * MM), shadow_opacity=0.2,
        )
        h["/rig/base"] = s.add_cylinder(
            "/rig/base", radius=base_radius, height=self.BASE_THICKNESS_M, color=c["base"], radial_segments=64,
            position=(0.0, 0.0, self.coil_bottom_z_m - 0.5 * self.BASE_THICKNESS_M),
        )
        self._add_coils(s, h)
        self._add_element(s, h)
        self._add_instruments(s, h)
        return h

    def _add_coils(self, s: Any, h: dict[str, Any]) -> None:
        """The coils: a winding node per coil at its centre, its core, inner ring and label children."""
        p, c = self.p, self.COLORS
        half = 0.5 * p.coil_height_m
        inner_ring = np.asarray(ring_segments(p.coil_inner_radius_m, 64), dtype=np.float32)
        for k in range(1, N_COILS + 1):
            x, y, top = self.coil_centre(k)
            name = f"/rig/coils/coil{k}"
            h[name] = s.add_cylinder(
                name, radius=p.coil_outer_radius_m, height=p.coil_height_m, color=signed_current_color(0.0, 1.0), radial_segments=64,
                position=(x, y, top - half),
            )
            h[f"{name}/core"] = s.add_cylinder(
                f"{name}/core", radius=p.iron_core_radius_m, height=p.coil_height_m + self.CORE_PROUD_M, color=c["core"], radial_segments=48,
                position=(0.0, 0.0, 0.5 * self.CORE_PROUD_M),
            )
            h[f"{name}/inner"] = s.add_line_segments(
                f"{name}/inner", points=inner_ring, colors=c["ring"], thickness=1.5, thickness_units="screen", position=(0.0, 0.0, half + 0.3 * MM),
            )
            outward = np.array([x, y]) / math.hypot(x, y)
            reach = p.coil_outer_radius_m + self.LABEL_GAP_M
            h[f"{name}/label"] = s.add_label(
                f"{name}/label", text=f"coil {k}", position=(reach * outward[0], reach * outward[1], half),
                anchor="center-left" if outward[0] >= -1e-9 else "center-right", font_screen_scale=0.8,
            )

    def _add_element(self, s: Any, h: dict[str, Any]) -> None:
        """The suspended element: a frame at its pose (body axis x-bar along local x), and its ghost."""
        c = self.COLORS
        r, length = self.core_radius_m, self.p.core_length_m
        h["/rig/element"] = s.add_frame("/rig/element", show_axes=False)
        h["/rig/element/body"] = s.add_cylinder("/rig/element/body", radius=r, height=length, color=c["element"], wxyz=_X_FROM_Z)
        cap = self.CAP_LENGTH_M + self.CAP_PROUD_M
        h["/rig/element/north"] = s.add_cylinder(
            "/rig/element/north", radius=r + self.CAP_PROUD_M, height=cap, color=c["north"], wxyz=_X_FROM_Z,
            position=(0.5 * length + self.CAP_PROUD_M - 0.5 * cap, 0.0, 0.0),
        )
        start, end = (0.5 * length + d for d in self.MOMENT_ARROW_M)
        h["/rig/element/moment"] = s.add_arrows(
            "/rig/element/moment", points=np.array([[[start, 0.0, 0.0], [end, 0.0, 0.0]]], dtype=np.float32), colors=c["north"],
            shaft_radius=0.4 * MM, head_radius=1.1 * MM, head_length=2.5 * MM,
        )
        h["/rig/ghost"] = s.add_frame("/rig/ghost", show_axes=False)
        h["/rig/ghost/outline"] = s.add_line_segments(
            "/rig/ghost/outline", points=np.asarray(self.ghost_segments(), dtype=np.float32), colors=c["ghost"], thickness=1.5,
            thickness_units="screen",
        )

    def _add_instruments(self, s: Any, h: dict[str, Any]) -> None:
        """The support (a cradle plate on a post down to the base plate between the coils), the
        shadow-sensor beams and the ruler."""
        c, length = self.COLORS, self.p.core_length_m
        lx, ly, lz = self.CRADLE_SIZE_M
        h["/rig/support"] = s.add_box("/rig/support", color=c["support"], dimensions=(lx, ly, lz))
        rest_bottom = self.support_top_z_m(SUPPORT_Z_M) - lz
        post = rest_bottom - (self.coil_bottom_z_m - 5.0 * MM)  # 5 mm into the base plate at rest
        h["/rig/support/post"] = s.add_cylinder(
            "/rig/support/post", radius=self.POST_RADIUS_M, height=post, color=c["support"], position=(0.0, 0.0, -0.5 * lz - 0.5 * post),
        )
        # Shadow-sensor beams: the valid ones and the lost ones.
        empty = np.zeros((1, 2, 3), dtype=np.float32)
        h["/rig/sensors/beams"] = s.add_line_segments("/rig/sensors/beams", points=empty, colors=c["beam"], thickness=2.0, thickness_units="screen")
        h["/rig/sensors/lost"] = s.add_line_segments(
            "/rig/sensors/lost", points=empty, colors=c["lost"], thickness=3.0, thickness_units="screen", visible=False,
        )
        # A ruler beside the element's -x end, true scale, ticks pointing away from the element.
        rx = -(0.5 * length + self.RULER_X_GAP_M)
        h["/rig/ruler"] = s.add_line_segments(
            "/rig/ruler",
            points=np.asarray(ruler_segments((rx, 0.0, -self.RULER_HALF_M), (0, 0, 1), (-1, 0, 0), 2 * self.RULER_HALF_M, 1.0 * MM, 0.8 * MM),
                              dtype=np.float32),
            colors=c["ruler"], thickness=1.2, thickness_units="screen",
        )
        for mm in (-10, 0, 10):
            h[f"/rig/ruler/mm{mm}"] = s.add_label(
                f"/rig/ruler/mm{mm}", text=f"{mm:+d} mm" if mm else "0", position=(rx - 3.0 * MM, 0.0, mm * MM), anchor="center-right",
                font_screen_scale=0.7,
            )

    def apply(self, handles: dict[str, Any], channels: Mapping[str, float], params: Mapping[str, float], magnification: float) -> None:
        """Move the nodes to one sample (call inside ``server.atomic()``)."""
        if handles is not self._applied_to:  # built anew: nothing applied to these yet
            self._applied, self._applied_to = {}, handles
        apply_nodes(handles, self.nodes(channels, params, magnification), self._applied)
