"""Scene builders: each rig draws itself; the mapping from a sample to node poses is a pure
function (unit-tested without a browser), the viser part only applies it.

World frame of the 3D view: z up, metres, true scale. A rig whose own axis points down (the
balls rig) is flipped here. Displacements from the setpoint can be magnified for motions too
small to see; the factor is shown in the scene.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from twin.rigs.balls import BallsParams


@dataclass(frozen=True)
class NodeState:
    """What one scene node shows: position in the world frame (m), visibility, colour (0-255)."""

    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    visible: bool = True
    color: tuple[int, int, int] | None = None


def current_color(current_a: float, limit_a: float) -> tuple[int, int, int]:
    """Blue at 0 A through to red at the amplifier's limit."""
    x = float(np.clip(current_a / limit_a if limit_a > 0 else 0.0, 0.0, 1.0))
    return int(40 + 215 * x), int(80 * (1 - abs(2 * x - 1))), int(255 * (1 - x))


def _magnified(value: float, reference: float, magnification: float) -> float:
    return reference + magnification * (value - reference)


class BallsScene:
    """EM on top, PM ball below it, target ball below that, the target's stand; setpoint ghosts."""

    COIL_RADIUS_M = 0.012
    COIL_HEIGHT_M = 0.015
    CORE_RADIUS_M = 0.006

    def __init__(self, params: BallsParams | None = None) -> None:
        self.p = params or BallsParams()

    def nodes(self, channels: Mapping[str, float | None], params: Mapping[str, float], magnification: float = 1.0) -> dict[str, NodeState]:
        """Node states for one sample (rig frame: z down from the EM face; world: z up)."""

        def value(name: str) -> float | None:
            v = channels.get(name)
            return None if v is None or not np.isfinite(v) else float(v)

        z1, z2 = value("position/z1"), value("position/z2")
        sp1, sp2 = value("setpoint/z1"), value("setpoint/z2")
        current = value("current/coil") or 0.0
        out: dict[str, NodeState] = {
            "/rig/em/coil": NodeState((0.0, 0.0, self.COIL_HEIGHT_M / 2), True, current_color(current, params.get("current_limit_a", 1.0))),
        }
        z1_shown = _magnified(z1, sp1, magnification) if z1 is not None and sp1 is not None else z1
        z2_shown = _magnified(z2, sp2, magnification) if z2 is not None and sp2 is not None else z2
        out["/rig/pm"] = NodeState((0.0, 0.0, -z1_shown if z1_shown is not None else 0.0), z1_shown is not None)
        out["/rig/target"] = NodeState((0.0, 0.0, -z2_shown if z2_shown is not None else 0.0), z2_shown is not None)
        out["/rig/ghost/pm"] = NodeState((0.0, 0.0, -sp1 if sp1 is not None else 0.0), sp1 is not None)
        out["/rig/ghost/target"] = NodeState((0.0, 0.0, -sp2 if sp2 is not None else 0.0), sp2 is not None)
        stand = params.get("target_stand_z_m")
        out["/rig/stand"] = NodeState((0.0, 0.0, -(stand + self.p.r2_m) - 0.0025 if stand else 0.0), z2 is not None and stand is not None)
        return out

    def gap_segments(self, nodes: Mapping[str, NodeState]) -> np.ndarray:
        """Line segments (N, 2, 3) that make the gaps visible: EM face to PM, PM to target."""
        segments = []
        pm, target = nodes["/rig/pm"], nodes["/rig/target"]
        x = self.COIL_RADIUS_M + 0.004
        if pm.visible:
            segments.append([[x, 0.0, 0.0], [x, 0.0, pm.position[2] + self.p.r1_m]])
            if target.visible:
                segments.append([[x, 0.0, pm.position[2] - self.p.r1_m], [x, 0.0, target.position[2] + self.p.r2_m]])
        return np.array(segments, dtype=np.float32).reshape(-1, 2, 3)

    # --------------------------------------------------------------------------- viser part
    def build(self, scene: Any) -> dict[str, Any]:
        """Create the nodes; return their handles by name."""
        p = self.p
        h: dict[str, Any] = {}
        h["/rig/em/core"] = scene.add_cylinder(
            "/rig/em/core", radius=self.CORE_RADIUS_M, height=0.03, color=(120, 120, 130),
            position=(0.0, 0.0, 0.015),
        )
        h["/rig/em/coil"] = scene.add_cylinder(
            "/rig/em/coil", radius=self.COIL_RADIUS_M, height=self.COIL_HEIGHT_M, color=(40, 80, 255),
            position=(0.0, 0.0, self.COIL_HEIGHT_M / 2), opacity=0.85,
        )
        h["/rig/pm"] = scene.add_icosphere("/rig/pm", radius=p.r1_m, color=(200, 60, 60))
        h["/rig/target"] = scene.add_icosphere("/rig/target", radius=p.r2_m, color=(90, 90, 100))
        h["/rig/ghost/pm"] = scene.add_icosphere("/rig/ghost/pm", radius=p.r1_m, color=(60, 200, 90), opacity=0.25)
        h["/rig/ghost/target"] = scene.add_icosphere("/rig/ghost/target", radius=p.r2_m, color=(60, 200, 90), opacity=0.25)
        h["/rig/stand"] = scene.add_box("/rig/stand", color=(180, 160, 120), dimensions=(0.02, 0.02, 0.005))
        h["/rig/gaps"] = scene.add_line_segments(
            "/rig/gaps", points=np.zeros((1, 2, 3), dtype=np.float32), colors=(230, 180, 0), thickness=3, thickness_units="screen"
        )
        h["/rig/label"] = scene.add_label("/rig/label", text="", position=(-0.03, 0.0, 0.03))
        return h

    def camera(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(camera position, look-at) in the world frame, m."""
        return (0.09, -0.09, -0.005), (0.0, 0.0, -0.022)

    def apply(self, handles: dict[str, Any], channels: Mapping[str, float | None], params: Mapping[str, float], magnification: float) -> None:
        """Move the nodes to one sample (call inside ``server.atomic()``)."""
        nodes = self.nodes(channels, params, magnification)
        for name, state in nodes.items():  # viser's setters send only values that changed
            handle = handles[name]
            handle.position = state.position
            handle.visible = state.visible
            if state.color is not None:
                handle.color = state.color
        segments = self.gap_segments(nodes)
        handles["/rig/gaps"].visible = len(segments) > 0
        if len(segments):
            handles["/rig/gaps"].points = segments
        gap1, gap2 = channels.get("gap/em_pm"), channels.get("gap/pm_target")
        text = f"displacement x{magnification:g}"
        if gap1 is not None and np.isfinite(gap1):
            text += f" | EM-PM gap {gap1 * 1e3:.2f} mm"
        if gap2 is not None and np.isfinite(gap2):
            text += f" | PM-target gap {gap2 * 1e3:.2f} mm"
        handles["/rig/label"].text = text


SCENES: dict[str, Callable[[], Any]] = {"balls": BallsScene}
