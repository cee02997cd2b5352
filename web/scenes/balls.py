"""The balls rig (EM - PM ball - target ball) in 3D.

Rig frame (``twin/rigs/balls/``): one axis z, positive **down**, origin at the EM's charge on
its pole face. World frame of the view: z up, so a body at rig depth z is drawn at world
z = -z; x is across the screen in the front view, y away from the viewer.

What is drawn, and from what:

- the EM (core and coil, the coil coloured by its current, unipolar 0..limit) held by a column
  and an arm, a tray and a ground grid under the rig;
- the PM ball and the target ball at their positions, each setpoint as a thin green ring
  around where the ball's equator should be (a ring, not a coincident translucent sphere:
  that z-fights with the ball);
- the target's stand (indirect mode), at ``params.target_stand_z_m``;
- a ruler in mm below the pole face (true scale) and yellow bars beside it over the gaps;
- the transmission-type laser position sensors of the paper (Figs. 4, 10): an emitter and a
  receiver head on either side of each ball, along y, and the beam at the height the sensor
  reads (``measured/z*``, with its detection error). The paper gives no sensor window; the
  twin fixes only its far edges (``pm_sensor_max_m``, ``target_sensor_max_m``); the near
  edges drawn here (10 mm for the PM, the PM window's far edge for the target) are a choice;
- force arrows beside the bodies (a free-body diagram, up = world +z): on the PM the EM's pull
  and its weight; on the target (indirect) the PM's pull with the EM's direct pull on top of
  it, and its weight. The rig publishes no force channels, so the forces are the rig's own
  model (eqs. 1, 4, 5: ``BallsParams`` coefficients and ``pm_target_force``) evaluated at the
  true positions and the coil current of the sample;
- no status label over the rig: gaps, magnification and clamping are in ``caption()``; the only
  3D text is the ruler's marks, the force values beside their arrows and, when magnified, a
  short note under the ruler ("offsets x50, PM clamped"). Labels are anchored so that
  their text runs away from the rig.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from twin.rigs.balls import CALIBRATED, BallsParams, coil_force, pm_target_force
from web.scenes.base import (
    Camera,
    NodeState,
    Segments,
    apply_nodes,
    current_color,
    finite,
    force_arrow,
    magnification_text,
    magnify_value,
    orbit,
    quat_from_rotvec,
    ring_segments,
    ruler_segments,
)

MM = 1e-3


@dataclass(frozen=True)
class BallsForces:
    """Vertical forces on the two bodies, N, world frame (positive up).

    Attributes:
        em_on_pm_n: the EM's pull on the PM (eq. 1's second term).
        weight_pm_n: the PM's weight, -M1 g.
        target_on_pm_n: the target's pull on the PM, -f of eq. (5) (None: no target).
        pm_on_target_n: the PM's pull on the target, f of eq. (5).
        em_on_target_n: the EM's direct pull on the target, F2 of eq. (5).
        weight_target_n: the target's weight, -M2 g.
    """

    em_on_pm_n: float
    weight_pm_n: float
    target_on_pm_n: float | None = None
    pm_on_target_n: float | None = None
    em_on_target_n: float | None = None
    weight_target_n: float | None = None


@dataclass(frozen=True)
class BallsShown:
    """Where the bodies are drawn (rig frame, m, down from the pole face; None: absent).

    Attributes:
        z1_m, z2_m: PM and target centres as drawn (magnified about their setpoints).
        measured_z1_m, measured_z2_m: the sensor readings as drawn (same magnification).
        clamped: the bodies whose magnified offset was cut to the visible range.
    """

    z1_m: float | None
    z2_m: float | None
    measured_z1_m: float | None
    measured_z2_m: float | None
    clamped: tuple[str, ...]


def balls_forces(params: BallsParams, channels: Mapping[str, float | None]) -> BallsForces | None:
    """The rig model's forces for one sample (true positions, the coil current after the
    amplifier), N, world frame; None without a PM position."""
    p = params
    z1, z2 = finite(channels, "position/z1"), finite(channels, "position/z2")
    if z1 is None:
        return None
    current = finite(channels, "current/coil") or 0.0
    d_min = p.charge_distance_min_m
    # Rig frame, positive down (as in the plant), turned to world (up) by the minus signs.
    em_on_pm = float(coil_force(p.pm_em_coefficient_n_m2_a, current, z1 - p.r1_m, d_min))
    weight_pm = p.m1_kg * p.g_m_s2
    if z2 is None:
        return BallsForces(-em_on_pm, -weight_pm)
    f = float(pm_target_force(z1, z2, p.r1_m, p.r2_m, p.pm_target_coefficient_n_m2, d_min))
    em_on_target = float(coil_force(p.target_em_coefficient_n_m2_a, current, z2 - p.r2_m, d_min))
    return BallsForces(-em_on_pm, -weight_pm, f, -f, -em_on_target, -p.m2_kg * p.g_m_s2)


class BallsScene:
    """The balls rig's scene (``web.scenes.base.RigScene``)."""

    magnifications: tuple[float, ...] = (1.0, 10.0, 50.0, 200.0)
    """Display factors for the offsets from the setpoints: the PM's jitter is ~10 um (Fig. 3),
    visible from x50 on."""
    VISIBLE_RANGE_M = 4.0 * MM
    """A magnified offset is drawn at most this far from its setpoint, m (or at its true place
    when that is further): over the setpoints' travel the balls stay in view and clear of the
    EM (>= 7 mm away at the setpoints) and of each other (>= 9 mm)."""
    FORCE_SCALE_M_PER_N = 0.4
    """Force arrows: 0.4 mm per mN (the PM's weight, 25.7 mN, is 10 mm)."""

    # Drawing geometry, m (world frame). Not the model's: the model has point charges.
    CORE_RADIUS_M = 6.0 * MM
    CORE_HEIGHT_M = 30.0 * MM
    COIL_RADIUS_M = 12.0 * MM
    COIL_HEIGHT_M = 15.0 * MM
    COIL_LIFT_M = 0.5 * MM  # the coil's bottom above the pole face (no coincident faces)
    GAP_X_M = 15.0 * MM  # the gap bars
    RULER_X_M = 19.0 * MM
    RULER_LENGTH_M = 60.0 * MM
    ARROW_X_M = -14.0 * MM  # the force arrows, on the other side
    SENSOR_Y_M = 28.0 * MM  # emitter at -y, receiver at +y
    PM_SENSOR_NEAR_M = 10.0 * MM  # choice: the near edge of the PM sensor's window (rig z)
    COLUMN_XY_M = (-40.0 * MM, 30.0 * MM)  # back-left: out of the way of labels and arrows
    GHOST_RING_FACTOR = 1.35  # setpoint ring radius / ball radius

    def __init__(self, params: BallsParams | None = None) -> None:
        self.p = params or BallsParams()
        self._applied: dict[str, NodeState] = {}
        self._applied_to: object = None  # the handles ``_applied`` describes
        self.floor_z_m = -(self.p.tray_z_m + self.p.r1_m)
        """World z of the tray's surface, m: a dropped PM comes to rest on it."""

    # ------------------------------------------------------------------------- pure part
    def shown(self, channels: Mapping[str, float | None], magnification: float) -> BallsShown:
        """Where the bodies and the sensor beams are drawn for one sample (rig frame)."""
        clamped: list[str] = []

        def show(name: str | None, value: float | None, setpoint: float | None) -> float | None:
            if value is None or setpoint is None:
                return value
            drawn, cut = magnify_value(value, setpoint, magnification, self.VISIBLE_RANGE_M)
            if cut and name is not None:
                clamped.append(name)
            return drawn

        z1, z2 = finite(channels, "position/z1"), finite(channels, "position/z2")
        sp1, sp2 = finite(channels, "setpoint/z1"), finite(channels, "setpoint/z2")
        zm1, zm2 = finite(channels, "measured/z1"), finite(channels, "measured/z2")
        shown_z1, shown_z2 = show("PM", z1, sp1), show("target", z2, sp2)
        # The beams take the same magnification as their bodies (their noise is magnified too).
        return BallsShown(shown_z1, shown_z2, show(None, zm1, sp1), show(None, zm2, sp2), tuple(clamped))

    def forces(self, channels: Mapping[str, float | None], params: Mapping[str, float] | None = None) -> BallsForces | None:
        """The model's forces for one sample, N, world frame (``balls_forces``), of the plant as
        built with the calibrated ``params`` given (the rig's ``params.*``; the others: the paper's)."""
        built = {name: params[name] for name in CALIBRATED if name in (params or {})}
        return balls_forces(dataclasses.replace(self.p, **built) if built else self.p, channels)

    def force_nodes(self, forces: BallsForces | None, shown: BallsShown) -> dict[str, NodeState]:
        """Arrows and their labels: a free-body diagram beside each drawn body."""
        out: dict[str, NodeState] = {}
        s, x, shortest = self.FORCE_SCALE_M_PER_N, self.ARROW_X_M, 0.3 * MM  # m

        def arrow(name: str, anchor_z: float, force_n: float | None, label: str | None) -> float:
            """Draw one vertical arrow from world z ``anchor_z``; return where it ends."""
            if force_n is None:
                out[f"/rig/forces/{name}"] = NodeState(visible=False)
                return anchor_z
            points = force_arrow((x, 0.0, anchor_z), (0.0, 0.0, force_n), s, shortest)
            out[f"/rig/forces/{name}"] = NodeState(points=points)
            if points and label is not None:
                out[f"/rig/forces/{name}/label"] = NodeState(position=(x - 1.5 * MM, 0.0, anchor_z + 0.5 * s * force_n), text=label)
            return anchor_z + s * force_n

        def mn(force_n: float | None) -> str:
            return f"{abs(force_n or 0.0) * 1e3:.1f} mN"

        pm_z = None if forces is None or shown.z1_m is None else -shown.z1_m
        if pm_z is None or forces is None:
            for name in ("em_on_pm", "weight_pm", "pm_on_target", "em_on_target", "weight_target"):
                out[f"/rig/forces/{name}"] = NodeState(visible=False)
            return out
        arrow("em_on_pm", pm_z, forces.em_on_pm_n, f"EM pull {mn(forces.em_on_pm_n)}")
        arrow("weight_pm", pm_z, forces.weight_pm_n, f"weight {mn(forces.weight_pm_n)}")
        target_z = None if shown.z2_m is None else -shown.z2_m
        if target_z is None or forces.pm_on_target_n is None:
            for name in ("pm_on_target", "em_on_target", "weight_target"):
                out[f"/rig/forces/{name}"] = NodeState(visible=False)
            return out
        top = arrow(
            "pm_on_target", target_z, forces.pm_on_target_n,
            f"PM {mn(forces.pm_on_target_n)} + EM {mn(forces.em_on_target_n)}",
        )
        arrow("em_on_target", top, forces.em_on_target_n, None)
        arrow("weight_target", target_z, forces.weight_target_n, f"weight {mn(forces.weight_target_n)}")
        return out

    def sensor_heads(self, near_m: float, far_m: float) -> Segments:
        """Outlines of a sensor's emitter (-y) and receiver (+y) windows, world frame: its
        window spans rig depths ``near_m`` to ``far_m``."""
        w = 1.5 * MM
        segments = []
        for y in (-self.SENSOR_Y_M, self.SENSOR_Y_M):
            corners = [(-w, y, -near_m), (w, y, -near_m), (w, y, -far_m), (-w, y, -far_m)]
            segments += [(corners[i], corners[(i + 1) % 4]) for i in range(4)]
        return tuple(segments)

    def gap_segments(self, shown: BallsShown) -> Segments:
        """Bars over the drawn gaps, world frame: pole face to PM, PM to target."""
        x, p = self.GAP_X_M, self.p
        segments: list[tuple[tuple[float, float, float], tuple[float, float, float]]] = []
        if shown.z1_m is not None:
            segments.append(((x, 0.0, 0.0), (x, 0.0, -(shown.z1_m - p.r1_m))))
            if shown.z2_m is not None:
                segments.append(((x, 0.0, -(shown.z1_m + p.r1_m)), (x, 0.0, -(shown.z2_m - p.r2_m))))
        return tuple(segments)

    def nodes(self, channels: Mapping[str, float | None], params: Mapping[str, float], magnification: float = 1.0) -> dict[str, NodeState]:
        """Every moving node's state for one sample (``params``: the rig's ``params.*``)."""
        p = self.p
        shown = self.shown(channels, magnification)
        sp1, sp2 = finite(channels, "setpoint/z1"), finite(channels, "setpoint/z2")
        current = finite(channels, "current/coil") or 0.0
        with_target = shown.z2_m is not None

        def at(z: float | None) -> NodeState:
            return NodeState(position=(0.0, 0.0, -z), visible=True) if z is not None else NodeState(visible=False)

        out: dict[str, NodeState] = {
            "/rig/em/coil": NodeState(color=current_color(current, params.get("current_limit_a", 1.0))),
            "/rig/pm": at(shown.z1_m),
            "/rig/target": at(shown.z2_m),
            "/rig/ghost/pm": at(sp1),
            "/rig/ghost/target": at(sp2),
            "/rig/sensors/pm/beam": at(shown.measured_z1_m),
            "/rig/sensors/target": NodeState(visible=with_target),
            "/rig/sensors/target/beam": at(shown.measured_z2_m),
            "/rig/gaps": NodeState(points=self.gap_segments(shown)),
        }
        stand = params.get("target_stand_z_m")
        if with_target and stand is not None and math.isfinite(stand):
            out["/rig/stand"] = NodeState(position=(0.0, 0.0, -(stand + p.r2_m) - 1.5 * MM))
        else:
            out["/rig/stand"] = NodeState(visible=False)
        out.update(self.force_nodes(self.forces(channels, params), shown))
        note = f"offsets x{magnification:g}" + (f", {' and '.join(shown.clamped)} clamped" if shown.clamped else "")
        out["/rig/label"] = NodeState(visible=magnification != 1.0, text=note)
        return out

    def caption(self, channels: Mapping[str, float], magnification: float) -> str:
        """Gaps (mm), magnification and clamping, the arrows' scale: one short line."""
        parts = []
        gap1, gap2 = finite(channels, "gap/em_pm"), finite(channels, "gap/pm_target")
        if gap1 is not None:
            parts.append(f"EM-PM gap {gap1 * 1e3:.2f} mm")
        if gap2 is not None:
            parts.append(f"PM-target gap {gap2 * 1e3:.2f} mm")
        parts.append(magnification_text(magnification, self.shown(channels, magnification).clamped))
        parts.append(f"force arrows {self.FORCE_SCALE_M_PER_N:g} mm/mN")  # m/N = mm/mN
        return " | ".join(parts)

    def cameras(self) -> dict[str, Camera]:
        """Presets (position, look-at), m: the first frames the whole rig from the front."""
        deg = math.pi / 180.0
        return {
            "front": orbit((0.0, 0.0, -0.024), 0.1, -15 * deg, 10 * deg),
            # Oblique, not square on: square on, the ruler and the arrows would line up with the
            # bodies and their labels would cover them. The beams run across the view.
            "side": orbit((0.0, 0.0, -0.024), 0.1, -60 * deg, 6 * deg),
            "top": orbit((0.0, 0.0, -0.026), 0.12, -35 * deg, 40 * deg),
            "close-up": orbit((-0.002, 0.0, -0.013), 0.06, -15 * deg, 4 * deg),
        }

    # ------------------------------------------------------------------------- viser part
    def build(self, scene_api: Any) -> dict[str, Any]:
        """Create the nodes; return their handles by name."""
        p, s = self.p, scene_api
        h: dict[str, Any] = {}
        self._build_frame(s, h)
        # The bodies and their setpoint rings.
        h["/rig/pm"] = s.add_icosphere("/rig/pm", radius=p.r1_m, color=(200, 60, 60), subdivisions=4)
        h["/rig/target"] = s.add_icosphere("/rig/target", radius=p.r2_m, color=(95, 95, 110), subdivisions=4)
        for name, radius in (("pm", p.r1_m), ("target", p.r2_m)):
            h[f"/rig/ghost/{name}"] = s.add_line_segments(
                f"/rig/ghost/{name}", points=np.asarray(ring_segments(self.GHOST_RING_FACTOR * radius), dtype=np.float32),
                colors=(30, 170, 70), thickness=2.5, thickness_units="screen",
            )
        h["/rig/stand"] = s.add_cylinder("/rig/stand", radius=6.0 * MM, height=3.0 * MM, color=(185, 165, 125))
        post = 0.08
        h["/rig/stand/post"] = s.add_cylinder("/rig/stand/post", radius=1.2 * MM, height=post, color=(185, 165, 125), position=(0.0, 0.0, -1.5 * MM - post / 2))
        # Ruler (true scale, mm below the pole face) and the gap bars beside it.
        h["/rig/ruler"] = s.add_line_segments(
            "/rig/ruler",
            points=np.asarray(ruler_segments((self.RULER_X_M, 0.0, 0.0), (0, 0, -1), (1, 0, 0), self.RULER_LENGTH_M, 1.0 * MM, 0.8 * MM), dtype=np.float32),
            colors=(60, 60, 60), thickness=1.2, thickness_units="screen",
        )
        for k in range(0, int(round(self.RULER_LENGTH_M / MM)) + 1, 10):
            h[f"/rig/ruler/mm{k}"] = s.add_label(
                f"/rig/ruler/mm{k}", text=f"{k} mm", position=(self.RULER_X_M + 2.8 * MM, 0.0, -k * MM), anchor="center-left", font_screen_scale=0.7,
            )
        h["/rig/gaps"] = s.add_line_segments(
            "/rig/gaps", points=np.zeros((1, 2, 3), dtype=np.float32), colors=(230, 170, 0), thickness=4, thickness_units="screen",
        )
        # Laser sensors: heads along y, the beam at the reading.
        windows = {"pm": (self.PM_SENSOR_NEAR_M, p.pm_sensor_max_m), "target": (p.pm_sensor_max_m, p.target_sensor_max_m)}
        beam = np.array([[[0.0, -self.SENSOR_Y_M, 0.0], [0.0, self.SENSOR_Y_M, 0.0]]], dtype=np.float32)
        for name, (near, far) in windows.items():
            h[f"/rig/sensors/{name}"] = s.add_frame(f"/rig/sensors/{name}", show_axes=False)
            h[f"/rig/sensors/{name}/heads"] = s.add_line_segments(
                f"/rig/sensors/{name}/heads", points=np.asarray(self.sensor_heads(near, far), dtype=np.float32),
                colors=(120, 120, 140), thickness=1.5, thickness_units="screen",
            )
            h[f"/rig/sensors/{name}/beam"] = s.add_line_segments(
                f"/rig/sensors/{name}/beam", points=beam, colors=(235, 30, 30), thickness=1.5, thickness_units="screen",
            )
        self._build_forces(s, h)
        return h

    def _build_frame(self, s: Any, h: dict[str, Any]) -> None:
        """The ground, the frame (tray, column, arm) and the EM, into handles ``h``."""
        floor = self.floor_z_m
        h["/ground"] = s.add_grid(
            "/ground", width=0.3, height=0.3, cell_size=0.01, section_size=0.05, plane_color=(246, 246, 244), plane_opacity=1.0,
            cell_color=(215, 215, 215), section_color=(170, 170, 170), position=(0.0, 0.0, floor - 3.0 * MM), shadow_opacity=0.2,
        )
        # Frame: the tray, a column and an arm that hold the EM.
        h["/rig/frame/tray"] = s.add_box("/rig/frame/tray", color=(215, 208, 192), dimensions=(0.03, 0.03, 3.0 * MM), position=(0.0, 0.0, floor - 1.5 * MM))
        cx, cy = self.COLUMN_XY_M
        column_top = self.CORE_HEIGHT_M + 6.0 * MM
        h["/rig/frame/base"] = s.add_box("/rig/frame/base", color=(120, 120, 128), dimensions=(0.022, 0.022, 3.0 * MM), position=(cx, cy, floor - 1.5 * MM))
        h["/rig/frame/column"] = s.add_cylinder(
            "/rig/frame/column", radius=3.5 * MM, height=column_top - floor, color=(150, 150, 158), position=(cx, cy, (column_top + floor) / 2),
        )
        arm_length = math.hypot(cx, cy)
        h["/rig/frame/arm"] = s.add_box(
            "/rig/frame/arm", color=(150, 150, 158), dimensions=(arm_length, 8.0 * MM, 6.0 * MM),
            position=(cx / 2, cy / 2, self.CORE_HEIGHT_M + 3.0 * MM), wxyz=quat_from_rotvec((0.0, 0.0, math.atan2(cy, cx))),
        )
        # The EM: pole face at world z = 0.
        h["/rig/em/core"] = s.add_cylinder(
            "/rig/em/core", radius=self.CORE_RADIUS_M, height=self.CORE_HEIGHT_M, color=(120, 120, 130), position=(0.0, 0.0, self.CORE_HEIGHT_M / 2),
        )
        h["/rig/em/coil"] = s.add_cylinder(
            "/rig/em/coil", radius=self.COIL_RADIUS_M, height=self.COIL_HEIGHT_M, color=current_color(0.0, 1.0),
            position=(0.0, 0.0, self.COIL_LIFT_M + self.COIL_HEIGHT_M / 2),
        )

    def _build_forces(self, s: Any, h: dict[str, Any]) -> None:
        """The force arrows, their labels and the magnification note, into handles ``h``."""
        # Force arrows and their labels.
        # Coloured by the body that pulls: the EM (its coil's blue), the PM (its red), gravity (grey).
        colors = {"em_on_pm": (30, 110, 230), "weight_pm": (90, 90, 90), "pm_on_target": (200, 60, 60), "em_on_target": (30, 110, 230),
                  "weight_target": (90, 90, 90)}
        for name, color in colors.items():
            h[f"/rig/forces/{name}"] = s.add_arrows(
                f"/rig/forces/{name}", points=np.zeros((1, 2, 3), dtype=np.float32), colors=color,
                shaft_radius=0.35 * MM, head_radius=0.9 * MM, head_length=1.4 * MM, visible=False,
            )
            if name != "em_on_target":
                h[f"/rig/forces/{name}/label"] = s.add_label(f"/rig/forces/{name}/label", text="", anchor="center-right", font_screen_scale=0.7)
        # The magnification note sits under the ruler, whose reading it qualifies (above it, it
        # would run over the coil in the side view).
        h["/rig/label"] = s.add_label(
            "/rig/label", text="", position=(self.RULER_X_M, 0.0, -self.RULER_LENGTH_M - 3.0 * MM), anchor="top-left", font_screen_scale=0.8, visible=False,
        )

    def apply(self, handles: dict[str, Any], channels: Mapping[str, float], params: Mapping[str, float], magnification: float) -> None:
        """Move the nodes to one sample (call inside ``server.atomic()``)."""
        if handles is not self._applied_to:  # built anew: nothing applied to these yet
            self._applied, self._applied_to = {}, handles
        apply_nodes(handles, self.nodes(channels, params, magnification), self._applied)

