"""The Angstrom Stage (a 6-DOF platen floating in oil, 12 actuators, 6 capacitance probes) in 3D.

Rig frame (``twin/rigs/angstrom/``: ``kernel.py``, ``model.py``): the frame's axes, z up,
metres, origin at the platen's nominal centre. That is already the view's world frame: nothing
is turned. The platen's pose is the channels ``position/x|y|z`` (m) and ``angle/theta_x|y|z``
(rad), its attitude R = Rz Ry Rx (``model.rotation``).

What is drawn, and from what (``twin.rigs.angstrom.model`` for every size and place):

- the frame (``FRAME_SIZE_M``, 30 x 30 x 20 cm exterior) as a wireframe of its exterior and of
  its cavity (the platen's box plus the drawn actuator gap on every side), and its bottom wall as
  a plate whose top is ``BASE_DROP_M`` under the cavity's floor as the magnified views draw it
  (the bottom pads' faces stand proud of it). Side walls and lid are left open so that the
  platen shows. A ground grid under it;
- the platen (``PLATEN_SIZE_M``, 17 x 17 x 8 cm) as a box at its drawn pose, tinted red while the
  touchdown fault is latched;
- the setpoint pose as a thin green outline of the platen's twelve edges, ``GHOST_MARGIN_M``
  outside them (a coincident box would z-fight with the platen);
- the twelve actuators (E-cores potted into the frame) as pads of ``PAD_WIDTH_M`` x
  ``PAD_LENGTH_M`` (60 x 25 mm), ``PAD_DEPTH_M`` deep, each on the frame side of its gap: the pad
  face at p_k + g_k n_k (``ELEMENTS``: point p_k on the platen, normal n_k, the direction in
  which the platen closes the gap), facing the platen. Coloured by ``current/a1..a12`` with the
  one-sided map (blue 0 A to red at ``params.current_limit_a``, default 1 A; grey while a current
  is absent). Choice (the paper's Fig. 3 is not in its text): a pad's 60 mm side is horizontal on
  the side faces and tangential about z on the top and bottom faces;
- the six capacitance probes c1..c6 as discs of ``PROBE_RADIUS_M`` (10 mm) on cylinders, their
  faces likewise across their gaps; brass, red while the probe reads the end of its ADC range
  (``measured/c*`` within 0.1 % of ``PROBE_RANGE_M`` from the nominal gap);
- a small label per element (depth-tested: hidden behind the platen);
- six gap gauges beside the frame (+x, in its front plane): a bar per probe whose height is the
  probe's gap ``measured/c1..c6`` (true value, ``GAUGE_M_PER_M`` metres of bar per metre of
  gap), with lines at the nominal 100 um and the ADC range's ends (50 and 150 um);
- a 10 mm ruler (1 mm ticks) beside the platen's front-left vertical edge; its label tells how
  much true offset 10 mm are at the selected magnification.

Gaps and magnification. The gaps (100 and 300 um) and the motion (nm to um) are invisible next to
a 17 cm platen, so both are drawn larger when magnified:

- the gaps are drawn ``gap_scale(M) = min(M, GAP_SCALE)`` times their true null gaps (the nominal
  gaps plus ``params.actuator_null_gap_error_m`` / ``probe_null_gap_error_m`` times the rig's
  error patterns, as the plant has them): at x1 the true gaps, in the magnified views (x1000 and
  up) 50 times (a 300 um gap is drawn 15 mm, a 100 um one 5 mm); pads, probes and cavity move
  with the scale;
- the platen's displacement from its setpoint and its rotation from the setpoint attitude are
  drawn M times larger (``base.magnify_position``, ``base.magnify_rotation``), cut to at most
  ``TRAVEL_FRACTION`` x ``gap_scale`` x 100 um per axis (2 mm at x50 gaps) and
  ``ANGLE_PER_GAP_SCALE`` x ``gap_scale`` per axis (10 mrad): the film of a probe, the thinnest
  drawn gap (>= 4 mm with the largest null-gap error), then closes by at most 2.75 mm, so the
  drawn platen never meets a drawn pad or probe (tests/test_scenes.py checks it at the travel's
  extremes). Magnified, a touchdown is therefore not drawn as contact: the platen turns red and
  the caption says so. At x1 the pose is the truth;
- in velocity mode (no position setpoints, ``setpoint/x..theta_z`` NaN) an axis is magnified
  about the nominal pose (0) instead: the open-loop scan is seen moving until it reaches the
  visible range. The setpoint outline is then hidden;
- the default is x10000 (unlike the other rigs' x1: here nothing would visibly move): 100 nm of
  error are drawn 1 mm; x1 (the truth), x1000 (um-sized steps and scans) and x100000 (nm noise)
  are offered.

Nothing is written over the rig but the element names, the gauges' marks and the ruler's note;
offsets, magnification, clamping and faults are in ``caption()``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from twin.rigs.angstrom import (
    ACTUATOR_ERROR_PATTERN,
    ALARM_CURRENT_LIMITED,
    ALARM_PROBE_AT_RANGE,
    AXES,
    FAULT_TOUCHDOWN,
    PROBE_ERROR_PATTERN,
    PROBE_RANGE_M,
    model,
)
from web.scenes.angstrom_parts import box_edges, element_axes, quat_from_matrix, vec3
from web.scenes.base import (
    Camera,
    NodeState,
    Quat,
    Rgb,
    Segments,
    Vec3,
    apply_nodes,
    current_color,
    finite,
    magnify_position,
    magnify_rotation,
    orbit,
    quat_from_rotvec,
    quat_multiply,
    ruler_segments,
)

MM, UM, NM = 1e-3, 1e-6, 1e-9
POSE_CHANNELS = tuple(f"angle/{a}" if a.startswith("theta") else f"position/{a}" for a in AXES)
"""The pose's channels in the rig's order x, y, z (m), theta_x, theta_y, theta_z (rad)."""
ACTUATORS = tuple(e.name for e in model.ACTUATORS)
PROBES = tuple(e.name for e in model.PROBES)
DEFAULT_CURRENT_LIMIT_A = 1.0
"""``params.current_limit_a``'s default: the colour scale's full range when no setting is known."""


def platen_attitude(theta_x: float, theta_y: float, theta_z: float) -> Quat:
    """The platen's attitude R = Rz(theta_z) Ry(theta_y) Rx(theta_x) (rad) as a quaternion
    (``model.rotation``)."""
    qx, qy, qz = (quat_from_rotvec(v) for v in ((theta_x, 0.0, 0.0), (0.0, theta_y, 0.0), (0.0, 0.0, theta_z)))
    return quat_multiply(qz, quat_multiply(qy, qx))


def _signed(value: float, digits: int) -> str:
    """``value`` with its sign and ``digits`` decimals; no "-0.0" for what rounds to zero."""
    return f"{round(value, digits) + 0.0:+.{digits}f}"


def length_text(value_m: float) -> str:
    """A signed length in nm, or in um from 1 um on."""
    return f"{_signed(value_m / NM, 1)} nm" if abs(value_m) < UM else f"{_signed(value_m / UM, 3)} µm"


def _size_text(value_m: float) -> str:
    """An unsigned length for the ruler's note: nm below 1 um, um below 1 mm."""
    if value_m < UM:
        return f"{value_m / NM:.3g} nm"
    return f"{value_m / UM:.3g} µm" if value_m < MM else f"{value_m / MM:.3g} mm"


def at_range_of(gap_m: float | None) -> bool:
    """Whether a probe's gap reading (m) is at an end of its ADC range (within 0.1 %)."""
    return gap_m is not None and abs(gap_m - model.PROBE_GAP_M) >= 0.999 * PROBE_RANGE_M


def _param(params: Mapping[str, float], name: str, default: float) -> float:
    value = params.get(name, default)
    return float(value) if value is not None and math.isfinite(value) else default


@dataclass(frozen=True)
class AngstromShown:
    """Where the platen is drawn for one sample (world frame; None: absent).

    Attributes:
        pose: the true pose (x, y, z m; theta_x, theta_y, theta_z rad), None without one.
        setpoint: the setpoint pose, None when any of its channels is absent (velocity mode).
        about: the pose each axis is magnified about: its setpoint, or 0 (nominal) without one.
        position_m: the platen's centre as drawn.
        wxyz: its attitude as drawn.
        gap_scale: the factor the gaps are drawn with.
        clamped: which magnified offsets were cut to the visible range ("position", "attitude").
    """

    pose: tuple[float, ...] | None
    setpoint: tuple[float, ...] | None
    about: tuple[float, ...]
    position_m: Vec3 | None
    wxyz: Quat | None
    gap_scale: float
    clamped: tuple[str, ...]


class AngstromScene:
    """The Angstrom Stage's scene (``web.scenes.base.RigScene``)."""

    magnifications: tuple[float, ...] = (1e4, 1.0, 1e3, 1e5)
    """Display factors for the offsets from the setpoints, the default first: x10000 draws 100 nm
    as 1 mm (steps, disturbances), x1 is the truth (nothing visibly moves), x1000 um-sized steps
    and scans, x100000 the nm noise."""
    GAP_SCALE = 50.0
    """Magnified views draw the gaps this many times their true size: 15 mm for 300 um."""
    TRAVEL_FRACTION = 0.4
    """A drawn displacement is at most this fraction of the drawn nominal probe gap per axis."""
    ANGLE_PER_GAP_SCALE = 2e-4
    """A drawn rotation is at most this times ``gap_scale`` per axis, rad (10 mrad at x50)."""

    # Drawing choices, m (world frame); the rig's sizes are twin.rigs.angstrom.model's.
    PAD_DEPTH_M = 40.0 * MM  # an E-core's depth behind its face
    BASE_DROP_M = 3.0 * MM  # the bottom plate's top under the drawn cavity's floor: the pads' faces stand proud (no coplanar faces)
    PROBE_LENGTH_M = 40.0 * MM
    GHOST_MARGIN_M = 0.5 * MM  # the setpoint outline outside the platen's edges
    LABEL_GAP_M = 4.0 * MM  # element labels beyond the element's outer end
    GAUGE_ORIGIN_M = (0.175, -0.15, -0.10)  # first gauge bar's foot: right of the frame, its front plane
    GAUGE_SPACING_M = 14.0 * MM
    GAUGE_M_PER_M = 400.0  # bar height per gap: 100 um -> 40 mm
    RULER_CORNER_M = 8.0 * MM  # the ruler this far beyond the platen's front-left edge in x and y
    RULER_LENGTH_M = 10.0 * MM

    COLORS = {
        "platen": (186, 190, 198), "touchdown": (215, 95, 95), "ghost": (30, 170, 70), "frame": (110, 112, 120),
        "cavity": (160, 165, 175), "base": (150, 154, 162), "probe": (205, 172, 92), "at_range": (230, 0, 0),
        "absent": (150, 150, 150), "gauge": (245, 165, 0), "scale": (90, 90, 90), "nominal": (30, 170, 70), "ruler": (60, 60, 60),
    }

    def __init__(self) -> None:
        self._applied: dict[str, NodeState] = {}
        self._applied_to: object = None  # the handles ``_applied`` describes
        self.platen_half_m = tuple(0.5 * s for s in model.PLATEN_SIZE_M)
        self.frame_half_m = tuple(0.5 * s for s in model.FRAME_SIZE_M)
        self.base_top_z_m = -(self.platen_half_m[2] + self.GAP_SCALE * model.ACTUATOR_GAP_M + self.BASE_DROP_M)
        """The frame's bottom plate's top, m: under the cavity's floor as the magnified views draw it."""

    # ------------------------------------------------------------------------- geometry
    def gap_scale(self, magnification: float) -> float:
        """The factor the gaps are drawn with: the magnification, at most ``GAP_SCALE``."""
        return float(min(max(magnification, 1.0), self.GAP_SCALE))

    def limits(self, magnification: float) -> tuple[float, float]:
        """(per-axis displacement m, per-axis rotation rad) a magnified pose may be drawn from
        its setpoint."""
        k = self.gap_scale(magnification)
        return self.TRAVEL_FRACTION * k * model.PROBE_GAP_M, self.ANGLE_PER_GAP_SCALE * k

    @staticmethod
    def null_gaps(params: Mapping[str, float]) -> np.ndarray:
        """(18,) the plant's null gaps, m: nominal plus the mismatch params times the rig's
        patterns (``AngstromRig.true_null_gaps``); 0 for a param not known."""
        actuator = _param(params, "actuator_null_gap_error_m", 0.0)
        probe = _param(params, "probe_null_gap_error_m", 0.0)
        return model.nominal_gaps() + np.concatenate([actuator * ACTUATOR_ERROR_PATTERN, probe * PROBE_ERROR_PATTERN])

    def face_centres(self, magnification: float, params: Mapping[str, float]) -> np.ndarray:
        """(18, 3) each element's frame-side face centre, world frame: p_k + s g_k n_k (s the gap
        scale, g_k its null gap)."""
        g = self.gap_scale(magnification) * self.null_gaps(params)
        return model.points() + g[:, None] * model.normals()

    def cavity_size(self, magnification: float) -> Vec3:
        """The drawn cavity: the platen plus the drawn nominal actuator gap on every side, m."""
        g = 2.0 * self.gap_scale(magnification) * model.ACTUATOR_GAP_M
        return vec3(np.asarray(model.PLATEN_SIZE_M) + g)

    def gauge_x(self, k: int) -> float:
        """Probe c``k``'s (1..6) gauge bar, world x."""
        return self.GAUGE_ORIGIN_M[0] + (k - 1) * self.GAUGE_SPACING_M

    def gauge_segments(self, gaps_m: Sequence[float | None], probes: Sequence[int]) -> Segments:
        """Bars of the given probes (1..6) at their gaps (None: no bar), world frame."""
        x0, y, z = self.GAUGE_ORIGIN_M
        out = []
        for k in probes:
            gap = gaps_m[k - 1]
            if gap is None:
                continue
            height = self.GAUGE_M_PER_M * min(max(gap, 0.0), 2.0 * model.PROBE_GAP_M)
            out.append(((self.gauge_x(k), y, z), (self.gauge_x(k), y, z + height)))
        return tuple(out)

    def gauge_marks(self) -> dict[str, float]:
        """Scale lines of the gauges: name -> gap, m."""
        return {"low": model.PROBE_GAP_M - PROBE_RANGE_M, "nominal": model.PROBE_GAP_M, "high": model.PROBE_GAP_M + PROBE_RANGE_M}

    # ------------------------------------------------------------------------- pure part
    def shown(self, channels: Mapping[str, float | None], magnification: float) -> AngstromShown:
        """Where the platen is drawn for one sample."""
        values = [finite(channels, name) for name in POSE_CHANNELS]
        setpoints = [finite(channels, f"setpoint/{a}") for a in AXES]
        setpoint = tuple(setpoints) if all(v is not None for v in setpoints) else None
        about = tuple(sp if sp is not None else 0.0 for sp in setpoints)  # no setpoint: the nominal pose
        k = self.gap_scale(magnification)
        if any(v is None for v in values):
            return AngstromShown(None, setpoint, about, None, None, k, ())  # type: ignore[arg-type]
        pose = tuple(float(v) for v in values)  # type: ignore[arg-type]
        limit_m, limit_rad = self.limits(magnification)
        clamped: list[str] = []
        position, cut = magnify_position(pose[:3], about[:3], magnification, limit_m)
        if cut:
            clamped.append("position")
        wxyz, cut = magnify_rotation(platen_attitude(*pose[3:]), platen_attitude(*about[3:]), magnification, limit_rad)
        if cut:
            clamped.append("attitude")
        return AngstromShown(pose, setpoint, about, position, wxyz, k, tuple(clamped))

    def nodes(self, channels: Mapping[str, float | None], params: Mapping[str, float], magnification: float = 1.0) -> dict[str, NodeState]:
        """Every moving node's state for one sample (``params``: the rig's ``params.*``)."""
        c = self.COLORS
        shown = self.shown(channels, magnification)
        limit = _param(params, "current_limit_a", DEFAULT_CURRENT_LIMIT_A)
        limit = limit if limit > 0 else DEFAULT_CURRENT_LIMIT_A
        fault = finite(channels, "fault")
        touchdown = fault is not None and bool(int(fault) & FAULT_TOUCHDOWN)
        out: dict[str, NodeState] = {}
        if shown.position_m is None or shown.wxyz is None:
            out["/rig/platen"] = NodeState(visible=False)
        else:
            out["/rig/platen"] = NodeState(position=shown.position_m, wxyz=shown.wxyz, color=c["touchdown"] if touchdown else c["platen"])
        if shown.setpoint is None:
            out["/rig/ghost"] = NodeState(visible=False)
        else:
            sp = shown.setpoint
            out["/rig/ghost"] = NodeState(position=(sp[0], sp[1], sp[2]), wxyz=platen_attitude(*sp[3:]))
        out["/rig/frame/cavity"] = NodeState(points=box_edges(self.cavity_size(magnification)))
        faces = self.face_centres(magnification, params)
        normals = model.normals()
        for i, name in enumerate(ACTUATORS):
            current = finite(channels, f"current/{name}")
            color: Rgb = c["absent"] if current is None else current_color(current, limit)
            centre = faces[i] + 0.5 * self.PAD_DEPTH_M * normals[i]
            out[f"/rig/actuators/{name}"] = NodeState(position=vec3(centre), color=color)
        for j, name in enumerate(PROBES):
            i = len(ACTUATORS) + j
            at_range = at_range_of(finite(channels, f"measured/{name}"))
            centre = faces[i] + 0.5 * self.PROBE_LENGTH_M * normals[i]
            out[f"/rig/probes/{name}"] = NodeState(position=vec3(centre), color=c["at_range"] if at_range else c["probe"])
        ends = [k for k, name in enumerate(PROBES, start=1) if at_range_of(finite(channels, f"measured/{name}"))]
        gaps = [finite(channels, f"measured/{name}") for name in PROBES]
        out["/rig/gauges/bars"] = NodeState(points=self.gauge_segments(gaps, [k for k in range(1, 7) if k not in ends]))
        out["/rig/gauges/at_range"] = NodeState(points=self.gauge_segments(gaps, ends))
        text = f"{self.RULER_LENGTH_M / MM:g} mm"
        if magnification != 1.0:
            text += f" = {_size_text(self.RULER_LENGTH_M / magnification)} offset (x{magnification:g})"
        out["/rig/ruler/label"] = NodeState(text=text)
        return out

    def caption(self, channels: Mapping[str, float], magnification: float) -> str:
        """Offsets from the setpoint (nm, or um from 1 um on; rotations in urad), the
        magnification, clamping, faults and alarms: one short line."""
        shown = self.shown(channels, magnification)
        parts = []
        if shown.pose is None:
            parts.append("no platen")
        else:
            offsets = [p - a for p, a in zip(shown.pose, shown.about)]
            linear = ", ".join(f"{a} {length_text(d)}" for a, d in zip(AXES[:3], offsets[:3]))
            angular = ", ".join(f"θ{a[-1]} {_signed(d / 1e-6, 3)} µrad" for a, d in zip(AXES[3:], offsets[3:]))
            with_setpoints = sum(finite(channels, f"setpoint/{a}") is not None for a in AXES)
            reference = "setpoint" if with_setpoints == 6 else "nominal" if with_setpoints == 0 else "setpoint (nominal where none)"
            parts.append(f"from {reference}: {linear}; {angular}")
        if magnification == 1.0:
            parts.append("true scale")
        else:
            about = "setpoint" if shown.setpoint is not None else "nominal pose"
            text = f"offsets x{magnification:g} about the {about}, gaps x{shown.gap_scale:g}"
            if shown.clamped:
                text += f" ({' and '.join(shown.clamped)} clamped to the visible range)"
            parts.append(text)
        fault, alarm = finite(channels, "fault"), finite(channels, "alarm")
        if fault is not None and int(fault) & FAULT_TOUCHDOWN:
            parts.append("touchdown")
        word = int(alarm) if alarm is not None else 0
        if word & ALARM_CURRENT_LIMITED:
            parts.append("current limited")
        if word & ALARM_PROBE_AT_RANGE:
            parts.append("probe at range")
        return " | ".join(parts)

    def cameras(self) -> dict[str, Camera]:
        """Presets (position, look-at), m: the first frames the frame, the platen and the gauges
        obliquely from the front (-y), sized for viser's 75 degree field of view."""
        deg = math.pi / 180.0
        hy = self.platen_half_m[1]
        return {
            "front": orbit((0.04, 0.0, -0.01), 0.5, -30 * deg, 25 * deg),  # oblique; the gauges on the right
            "side": orbit((0.0, 0.0, -0.01), 0.45, -90 * deg, 6 * deg),  # from -x: a6, c2 and c3 face the viewer
            "top": orbit((0.04, 0.0, 0.0), 0.5, 0.0, 85 * deg),  # nearly plan: x right, y up the screen
            "close-up": orbit((0.0, -hy, 0.0), 0.16, -25 * deg, 15 * deg),  # the -y face: c1 between a4 and a5, their gaps
        }

    # ------------------------------------------------------------------------- viser part
    def build(self, scene_api: Any) -> dict[str, Any]:
        """Create the nodes; return their handles by name."""
        h: dict[str, Any] = {}
        self._build_frame(scene_api, h)
        self._build_elements(scene_api, h)
        self._build_gauges(scene_api, h)
        self._build_ruler(scene_api, h)
        return h

    def _build_frame(self, s: Any, h: dict[str, Any]) -> None:
        """The ground grid, the frame (its exterior's and cavity's edges, its bottom plate), the
        platen and its setpoint outline."""
        c = self.COLORS
        fx, fy, fz = self.frame_half_m
        h["/ground"] = s.add_grid(
            "/ground", width=0.8, height=0.8, cell_size=0.01, section_size=0.05, plane_color=(246, 246, 244), plane_opacity=1.0,
            cell_color=(215, 215, 215), section_color=(170, 170, 170), position=(0.0, 0.0, -fz - 1.0 * MM), shadow_opacity=0.2,
        )
        # The frame: the exterior's and the cavity's edges, its bottom plate.
        h["/rig/frame/outline"] = s.add_line_segments(
            "/rig/frame/outline", points=np.asarray(box_edges(model.FRAME_SIZE_M), dtype=np.float32), colors=c["frame"], thickness=1.5,
            thickness_units="screen",
        )
        h["/rig/frame/cavity"] = s.add_line_segments(
            "/rig/frame/cavity", points=np.asarray(box_edges(self.cavity_size(self.magnifications[0])), dtype=np.float32), colors=c["cavity"],
            thickness=1.0, thickness_units="screen",
        )
        base = self.base_top_z_m + fz
        h["/rig/frame/base"] = s.add_box(
            "/rig/frame/base", color=c["base"], dimensions=(2 * fx, 2 * fy, base), position=(0.0, 0.0, -fz + 0.5 * base),
        )
        # The platen and its setpoint outline.
        h["/rig/platen"] = s.add_box("/rig/platen", color=c["platen"], dimensions=model.PLATEN_SIZE_M)
        ghost = np.asarray(model.PLATEN_SIZE_M) + 2.0 * self.GHOST_MARGIN_M
        h["/rig/ghost"] = s.add_line_segments(
            "/rig/ghost", points=np.asarray(box_edges(ghost), dtype=np.float32), colors=c["ghost"], thickness=1.5, thickness_units="screen",
        )

    def _build_elements(self, s: Any, h: dict[str, Any]) -> None:
        """The twelve actuators' pads and the six probes: a node per element at its body's centre,
        local z along its normal, a label beyond its outer end."""
        c = self.COLORS
        faces = self.face_centres(self.magnifications[0], {})
        for i, element in enumerate(model.ELEMENTS):
            axes = element_axes(element)
            wxyz = quat_from_matrix(axes)
            n = axes[:, 2]
            if element.name in ACTUATORS:
                name, depth = f"/rig/actuators/{element.name}", self.PAD_DEPTH_M
                h[name] = s.add_box(
                    name, color=current_color(0.0, DEFAULT_CURRENT_LIMIT_A), dimensions=(model.PAD_WIDTH_M, model.PAD_LENGTH_M, depth),
                    wxyz=wxyz, position=vec3(faces[i] + 0.5 * depth * n),
                )
            else:
                name, depth = f"/rig/probes/{element.name}", self.PROBE_LENGTH_M
                h[name] = s.add_cylinder(
                    name, radius=model.PROBE_RADIUS_M, height=depth, color=c["probe"], radial_segments=32, wxyz=wxyz,
                    position=vec3(faces[i] + 0.5 * depth * n),
                )
            h[f"{name}/label"] = s.add_label(
                f"{name}/label", text=element.name, position=(0.0, 0.0, 0.5 * depth + self.LABEL_GAP_M), anchor="center-center",
                font_screen_scale=0.6, depth_test=True,
            )

    def _build_gauges(self, s: Any, h: dict[str, Any]) -> None:
        """The six gap gauges beside the frame: bars, the at-range bars, scale lines and marks."""
        c = self.COLORS
        empty = np.zeros((1, 2, 3), dtype=np.float32)
        h["/rig/gauges/bars"] = s.add_line_segments("/rig/gauges/bars", points=empty, colors=c["gauge"], thickness=7.0, thickness_units="screen")
        h["/rig/gauges/at_range"] = s.add_line_segments(
            "/rig/gauges/at_range", points=empty, colors=c["at_range"], thickness=7.0, thickness_units="screen", visible=False,
        )
        x0, y, z0 = self.GAUGE_ORIGIN_M
        left, right = x0 - 0.5 * self.GAUGE_SPACING_M, self.gauge_x(6) + 0.5 * self.GAUGE_SPACING_M
        scale = [((left, y, z0), (right, y, z0))]
        for mark, gap in self.gauge_marks().items():
            z = z0 + self.GAUGE_M_PER_M * gap
            if mark == "nominal":
                h["/rig/gauges/nominal"] = s.add_line_segments(
                    "/rig/gauges/nominal", points=np.array([[[left, y, z], [right, y, z]]], dtype=np.float32), colors=c["nominal"],
                    thickness=1.5, thickness_units="screen",
                )
            else:
                scale.append(((left, y, z), (right, y, z)))
            h[f"/rig/gauges/marks/{mark}"] = s.add_label(
                f"/rig/gauges/marks/{mark}", text=f"{gap / UM:g} µm", position=(right + 2.0 * MM, y, z), anchor="center-left", font_screen_scale=0.55,
            )
        h["/rig/gauges/scale"] = s.add_line_segments(
            "/rig/gauges/scale", points=np.asarray(scale, dtype=np.float32), colors=c["scale"], thickness=1.0, thickness_units="screen",
        )
        for k in range(1, 7):
            h[f"/rig/gauges/c{k}"] = s.add_label(
                f"/rig/gauges/c{k}", text=f"c{k}", position=(self.gauge_x(k), y, z0 - 3.0 * MM), anchor="top-center", font_screen_scale=0.55,
            )
        top = z0 + self.GAUGE_M_PER_M * 2.0 * model.PROBE_GAP_M
        h["/rig/gauges/title"] = s.add_label(
            "/rig/gauges/title", text="probe gaps", position=(x0, y, top + 4.0 * MM), anchor="bottom-left", font_screen_scale=0.7,
        )

    def _build_ruler(self, s: Any, h: dict[str, Any]) -> None:
        """The ruler beside the platen's front-left vertical edge, its ticks pointing away from it,
        and its label."""
        c = self.COLORS
        hx, hy, _ = self.platen_half_m
        rx, ry = -(hx + self.RULER_CORNER_M), -(hy + self.RULER_CORNER_M)
        half = 0.5 * self.RULER_LENGTH_M
        h["/rig/ruler"] = s.add_line_segments(
            "/rig/ruler", points=np.asarray(ruler_segments((rx, ry, -half), (0, 0, 1), (-1, 0, 0), self.RULER_LENGTH_M, 1.0 * MM, 0.8 * MM), dtype=np.float32),
            colors=c["ruler"], thickness=1.2, thickness_units="screen",
        )
        h["/rig/ruler/label"] = s.add_label(
            "/rig/ruler/label", text="", position=(rx - 3.0 * MM, ry, half), anchor="center-right", font_screen_scale=0.7,
        )

    def apply(self, handles: dict[str, Any], channels: Mapping[str, float], params: Mapping[str, float], magnification: float) -> None:
        """Move the nodes to one sample (call inside ``server.atomic()``)."""
        if handles is not self._applied_to:  # built anew: nothing applied to these yet
            self._applied, self._applied_to = {}, handles
        apply_nodes(handles, self.nodes(channels, params, magnification), self._applied)
