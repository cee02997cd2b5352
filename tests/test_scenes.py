"""Rig scenes: the pure part (node states, colours, magnification, forces, arrows) without a
browser, then the balls scene drawn by Debian's chromium against ``maglev-twin serve``."""

from __future__ import annotations

import io
import math
import time

import numpy as np
import pytest

from tests.scene_doubles import FakeHandle, FakeSceneApi
from tests.test_dashboard import ARTIFACTS, wait_until
from twin import make_rig
from twin.rigs.balls import BallsParams
from twin.rigs.lamstf import AXIAL_ARM_M, SENSOR_ARM_M, SUPPORT_Z_M
from twin.rigs.lamstf_model import LamstfParams, axis_of
from web.scenes import (
    SCENES,
    BallsScene,
    LamstfScene,
    NodeState,
    RigScene,
    apply_nodes,
    current_color,
    scene_for,
    signed_current_color,
)
from web.scenes.base import (
    force_arrow,
    magnify_offset,
    magnify_pose,
    magnify_position,
    magnify_rotation,
    magnify_value,
    quat_from_rotvec,
    quat_multiply,
    ring_segments,
    rotvec_from_quat,
    ruler_segments,
)

MM = 1e-3
STAND = {"current_limit_a": 1.0, "target_stand_z_m": 36.89 * MM}


def sample(**values: float) -> dict[str, float]:
    channels = {name: float("nan") for name in make_rig("balls").info.channel_names}
    channels.update({k.replace("__", "/"): v for k, v in values.items()})
    return channels


def indirect_alpha(**extra: float) -> dict[str, float]:
    """Table 2 row alpha at rest: z1 = 17.41 mm, z2 = 35.89 mm, I = 0.40 A."""
    values = dict(
        position__z1=17.41 * MM, setpoint__z1=17.41 * MM, measured__z1=17.41 * MM, position__z2=35.89 * MM,
        setpoint__z2=35.89 * MM, measured__z2=35.89 * MM, current__coil=0.40, gap__em_pm=12.41 * MM, gap__pm_target=9.48 * MM,
    )
    values.update(extra)
    return sample(**values)


# ------------------------------------------------------------------------------- node states
def test_apply_nodes_sets_only_what_a_node_has_and_hides_without_updating():
    handles = {name: FakeHandle("x", name, {}) for name in ("a", "b", "c", "d")}
    apply_nodes(handles, {
        "a": NodeState(position=(1.0, 2.0, 3.0), wxyz=(1.0, 0.0, 0.0, 0.0), color=(1, 2, 3)),
        "b": NodeState(position=(4.0, 5.0, 6.0), visible=False),
        "c": NodeState(points=()),
        "d": NodeState(points=(((0.0, 0.0, 0.0), (0.0, 0.0, 1.0)),), text="hi"),
    })
    assert handles["a"].assigned == {"position": (1.0, 2.0, 3.0), "wxyz": (1.0, 0.0, 0.0, 0.0), "color": (1, 2, 3), "visible": True}
    assert handles["b"].assigned == {"visible": False}  # a hidden node gets nothing else
    assert handles["c"].assigned == {"visible": False}  # no segments: hidden
    points = handles["d"].assigned["points"]
    assert points.dtype == np.float32 and points.shape == (1, 2, 3)
    assert handles["d"].assigned["text"] == "hi" and "position" not in handles["d"].assigned


def test_apply_nodes_skips_what_it_applied_last_time():
    handle = FakeHandle("x", "a", {})
    applied: dict[str, NodeState] = {}
    apply_nodes({"a": handle}, {"a": NodeState(position=(1.0, 2.0, 3.0))}, applied)
    handle.assigned.clear()
    apply_nodes({"a": handle}, {"a": NodeState(position=(1.0, 2.0, 3.0))}, applied)
    assert handle.assigned == {}
    apply_nodes({"a": handle}, {"a": NodeState(position=(1.0, 2.0, 4.0))}, applied)
    assert handle.assigned == {"position": (1.0, 2.0, 4.0), "visible": True}
    scene, api = BallsScene(), FakeSceneApi()
    handles = scene.build(api)
    scene.apply(handles, indirect_alpha(), STAND, 1.0)
    for h in api.nodes.values():
        h.assigned.clear()
    scene.apply(handles, indirect_alpha(), STAND, 1.0)
    assert not any(h.assigned for h in api.nodes.values())  # a still rig: nothing assigned
    rebuilt = scene.build(FakeSceneApi())  # a rebuilt scene gets every node again
    scene.apply(rebuilt, indirect_alpha(), STAND, 1.0)
    assert rebuilt["/rig/pm"].assigned["position"] == pytest.approx((0.0, 0.0, -17.41 * MM))


# -------------------------------------------------------------------------------- colour maps
def test_current_colour_runs_from_blue_to_red():
    assert current_color(0.0, 1.0) == (40, 0, 255)
    assert current_color(1.0, 1.0) == (255, 0, 0)
    assert current_color(5.0, 1.0) == current_color(1.0, 1.0)
    assert current_color(-0.2, 1.0) == current_color(0.0, 1.0)


def test_signed_current_colour_is_blue_grey_red_and_saturates():
    grey, red, blue = signed_current_color(0.0, 14.0), signed_current_color(14.0, 14.0), signed_current_color(-14.0, 14.0)
    assert grey[0] == grey[1] == grey[2]
    assert red[0] > 200 and red[2] < 60 and blue[2] > 200 and blue[0] < 60
    assert signed_current_color(30.0, 14.0) == red and signed_current_color(-30.0, 14.0) == blue
    half_up, half_down = signed_current_color(7.0, 14.0), signed_current_color(-7.0, 14.0)
    assert red[0] > half_up[0] > grey[0] and blue[2] > half_down[2] > grey[2]
    assert signed_current_color(1.0, 0.0) == grey  # no limit known: neutral


# ------------------------------------------------------------------------------ magnification
def test_magnification_scales_the_offset_and_x1_is_the_truth():
    assert magnify_value(17.62 * MM, 17.61 * MM, 50.0, 4 * MM) == (pytest.approx(18.11 * MM), False)
    assert magnify_value(27.61 * MM, 17.61 * MM, 1.0, 4 * MM) == (pytest.approx(27.61 * MM), False)


def test_a_magnified_10_mm_error_stays_in_view_and_says_so():
    # The issue: x50 threw a ball off screen with a 10 mm error. Shown no further than its true place.
    shown, clamped = magnify_value(27.61 * MM, 17.61 * MM, 50.0, 4 * MM)
    assert clamped and shown == pytest.approx(27.61 * MM)
    shown, clamped = magnify_value(18.61 * MM, 17.61 * MM, 50.0, 4 * MM)  # 1 mm x50: cut to the range
    assert clamped and shown == pytest.approx(21.61 * MM)
    scene = BallsScene()
    channels = sample(position__z1=18.61 * MM, setpoint__z1=17.61 * MM, current__coil=0.3, gap__em_pm=13.61 * MM)
    assert scene.nodes(channels, STAND, 50.0)["/rig/pm"].position[2] == pytest.approx(-21.61 * MM)
    assert "x50" in scene.caption(channels, 50.0) and "PM clamped" in scene.caption(channels, 50.0)
    assert "clamped" not in scene.caption(channels, 1.0)


def test_clamping_a_vector_keeps_its_direction_and_respects_each_axis():
    shown, clamped = magnify_offset([3e-6, 4e-6, 0.0], 1e4, 0.01)  # 50 mm shown: cut to 10 mm on y
    assert clamped and shown == pytest.approx([7.5e-3, 10e-3, 0.0])
    shown, clamped = magnify_offset([1e-6, 1e-6, 1e-6], 1e3, [5e-3, 5e-3, 0.5e-3])
    assert clamped and shown == pytest.approx([0.5e-3] * 3)
    shown, clamped = magnify_offset([1e-9, 0.0, 0.0], 1e6, 1e-2)  # a nm rig at x1e6: 1 mm, fine
    assert not clamped and shown == pytest.approx([1e-3, 0.0, 0.0])
    p, clamped = magnify_position((0.0, 0.0, 0.1 + 2e-9), (0.0, 0.0, 0.1), 1e6, 5e-3)
    assert not clamped and p == pytest.approx((0.0, 0.0, 0.102))


def test_quaternion_helpers_round_trip():
    for v in ([0.0, 0.0, 0.0], [1e-3, -2e-3, 0.5e-3], [0.3, 1.2, -0.4], [0.0, 0.0, math.pi * 0.999]):
        assert rotvec_from_quat(quat_from_rotvec(v)) == pytest.approx(v, abs=1e-12)
    q = quat_from_rotvec([0.0, 0.0, math.pi / 2])
    assert quat_multiply(q, q) == pytest.approx(quat_from_rotvec([0.0, 0.0, math.pi]), abs=1e-12)
    assert np.linalg.norm(quat_from_rotvec([1.0, 2.0, 3.0])) == pytest.approx(1.0)


def test_rotations_are_magnified_about_the_setpoint_attitude():
    setpoint = quat_from_rotvec([0.0, 0.0, 0.4])  # a yawed setpoint: magnify about it, not about identity
    delta = [2e-3, -1e-3, 0.0]  # mrad-sized attitude error, as on LAMSTF
    actual = quat_multiply(quat_from_rotvec(delta), setpoint)
    shown, clamped = magnify_rotation(actual, setpoint, 10.0, 0.2)
    assert not clamped
    assert rotvec_from_quat(quat_multiply(shown, (setpoint[0], -setpoint[1], -setpoint[2], -setpoint[3]))) == pytest.approx([0.02, -0.01, 0.0], abs=1e-9)
    shown, clamped = magnify_rotation(actual, setpoint, 1e3, 0.2)  # 2 rad would be drawn: cut to 0.2
    assert clamped
    cut = rotvec_from_quat(quat_multiply(shown, (setpoint[0], -setpoint[1], -setpoint[2], -setpoint[3])))
    assert cut == pytest.approx([0.2, -0.1, 0.0], abs=1e-9)
    p, q, clamped = magnify_pose((1e-6, 0.0, 0.05), actual, (0.0, 0.0, 0.05), setpoint, 1.0, 1e-3, 0.1)
    assert not clamped and p == pytest.approx((1e-6, 0.0, 0.05)) and q == pytest.approx(actual)


# ---------------------------------------------------------------------------- drawing helpers
def test_force_arrow_ring_and_ruler_geometry():
    ((start, end),) = force_arrow((0.0, 0.0, 0.01), (0.0, 0.0, 0.025), 0.4)
    assert start == (0.0, 0.0, 0.01) and end == pytest.approx((0.0, 0.0, 0.02))
    assert force_arrow((0.0, 0.0, 0.0), (0.0, 0.0, 1e-6), 0.4, 1e-3) == ()
    assert force_arrow((0.0, 0.0, 0.0), (0.0, 0.0, float("nan")), 0.4) == ()
    ring = np.array(ring_segments(0.005, 32))
    assert ring.shape == (32, 2, 3) and np.allclose(np.linalg.norm(ring, axis=2), 0.005) and np.allclose(ring[..., 2], 0.0)
    ruler = np.array(ruler_segments((0.02, 0.0, 0.0), (0, 0, -1), (1, 0, 0), 0.06, 1e-3, 0.8e-3))
    assert ruler.shape == (1 + 61, 2, 3)
    assert ruler[0, 1] == pytest.approx([0.02, 0.0, -0.06])
    ticks = ruler[1:, 1, 0] - ruler[1:, 0, 0]
    assert ticks[0] == pytest.approx(2e-3) and ticks[5] == pytest.approx(1.28e-3) and ticks[1] == pytest.approx(0.8e-3)


# ------------------------------------------------------------------------------- registry
def test_registry_gives_a_scene_per_rig_and_none_for_a_rig_without_one():
    assert scene_for("lamstf-without-scene") is None
    for rig, factory in SCENES.items():
        scene = factory()
        assert isinstance(scene, RigScene), rig
        assert scene.magnifications[0] == 1.0 and all(m >= 1.0 for m in scene.magnifications)
        cameras = scene.cameras()
        assert next(iter(cameras)) == "front" and {"side", "close-up"} <= set(cameras)
        for position, look_at in cameras.values():
            assert np.linalg.norm(np.subtract(position, look_at)) > 0.02  # outside viser's near plane
    assert isinstance(scene_for("balls"), BallsScene)
    assert isinstance(scene_for("lamstf"), LamstfScene)


# ------------------------------------------------------------------------------- balls scene
def test_balls_scene_flips_the_downward_axis_and_hides_the_absent_target():
    scene = BallsScene()
    channels = sample(position__z1=17.6 * MM, setpoint__z1=17.61 * MM, measured__z1=17.62 * MM, current__coil=0.3)
    nodes = scene.nodes(channels, STAND)
    assert nodes["/rig/pm"].position == pytest.approx((0.0, 0.0, -17.6 * MM))
    assert nodes["/rig/ghost/pm"].position == pytest.approx((0.0, 0.0, -17.61 * MM))
    assert nodes["/rig/sensors/pm/beam"].position == pytest.approx((0.0, 0.0, -17.62 * MM))  # the reading, with its error
    assert nodes["/rig/pm"].visible and not nodes["/rig/target"].visible and not nodes["/rig/ghost/target"].visible
    assert not nodes["/rig/stand"].visible and not nodes["/rig/sensors/target"].visible
    assert nodes["/rig/em/coil"].color == current_color(0.3, 1.0)
    gaps = np.array(nodes["/rig/gaps"].points)
    assert gaps.shape == (1, 2, 3)
    assert gaps[0, 1, 2] - gaps[0, 0, 2] == pytest.approx(-(17.6 - 5.0) * MM)  # the EM-PM gap
    assert not nodes["/rig/label"].visible  # true scale: no magnification note


def test_balls_scene_magnifies_displacements_about_the_setpoint():
    scene = BallsScene()
    channels = sample(position__z1=17.62 * MM, setpoint__z1=17.61 * MM, position__z2=35.9 * MM, setpoint__z2=35.89 * MM, current__coil=0.4)
    nodes = scene.nodes(channels, STAND, magnification=100.0)
    assert nodes["/rig/pm"].position[2] == pytest.approx(-(17.61 + 100 * 0.01) * MM)
    assert nodes["/rig/target"].position[2] == pytest.approx(-(35.89 + 100 * 0.01) * MM)
    assert nodes["/rig/ghost/pm"].position[2] == pytest.approx(-17.61 * MM)  # the setpoint is not magnified
    assert nodes["/rig/target"].visible and nodes["/rig/stand"].visible
    assert nodes["/rig/stand"].position[2] == pytest.approx(-(36.89 + 4.0 + 1.5) * MM)  # its top under the resting ball
    assert len(nodes["/rig/gaps"].points) == 2
    assert nodes["/rig/label"].visible and "x100" in nodes["/rig/label"].text


def test_balls_forces_are_the_rig_models_and_balance_at_its_equilibria():
    p = BallsParams()
    scene = BallsScene(p)
    single = scene.forces(sample(position__z1=p.single_z10_m, current__coil=p.single_i0_a))
    assert single.em_on_pm_n > 0 and single.weight_pm_n == pytest.approx(-p.m1_kg * p.g_m_s2)
    assert single.em_on_pm_n + single.weight_pm_n == pytest.approx(0.0, abs=1e-12)  # Sec. III-B rests there
    assert single.pm_on_target_n is None
    f = scene.forces(indirect_alpha())
    assert f.pm_on_target_n > 0 and f.em_on_target_n > 0 and f.target_on_pm_n == -f.pm_on_target_n
    assert f.pm_on_target_n + f.em_on_target_n + f.weight_target_n == pytest.approx(0.0, abs=1e-12)  # M2 derived so
    assert f.em_on_pm_n + f.weight_pm_n + f.target_on_pm_n == pytest.approx(0.0, abs=2e-5)  # the paper's 1.5e-5 N
    assert scene.forces(sample()) is None


def test_balls_force_arrows_are_scaled_labelled_and_beside_the_rig():
    scene = BallsScene()
    f = scene.forces(indirect_alpha())
    nodes = scene.nodes(indirect_alpha(), STAND)
    s = scene.FORCE_SCALE_M_PER_N
    ((start, end),) = nodes["/rig/forces/em_on_pm"].points
    assert start[2] == pytest.approx(-17.41 * MM) and end[2] - start[2] == pytest.approx(s * f.em_on_pm_n)
    ((start, end),) = nodes["/rig/forces/weight_target"].points
    assert end[2] - start[2] == pytest.approx(s * f.weight_target_n) and f.weight_target_n < 0
    ((_, top),) = nodes["/rig/forces/pm_on_target"].points
    ((stacked, _),) = nodes["/rig/forces/em_on_target"].points
    assert stacked == pytest.approx(top)  # the EM's direct pull continues the PM's
    assert nodes["/rig/forces/em_on_pm/label"].text == f"EM pull {f.em_on_pm_n * 1e3:.1f} mN"
    assert nodes["/rig/forces/pm_on_target/label"].text == f"PM {f.pm_on_target_n * 1e3:.1f} mN + EM {f.em_on_target_n * 1e3:.1f} mN"
    single = scene.nodes(sample(position__z1=17.61 * MM, setpoint__z1=17.61 * MM, current__coil=0.3), STAND)
    assert single["/rig/forces/em_on_pm"].points and not single["/rig/forces/pm_on_target"].visible
    dropped = scene.nodes(sample(position__z1=60 * MM, setpoint__z1=17.61 * MM, current__coil=0.0), STAND)
    assert dropped["/rig/forces/em_on_pm"].points == ()  # no current, no pull: no arrow


def test_no_3d_label_sits_over_the_rig():
    scene = BallsScene()
    api = FakeSceneApi()
    handles = scene.build(api)
    labels = {name: h.kwargs.get("position", (0.0, 0.0, 0.0)) for name, h in api.nodes.items() if h.kind == "add_label"}
    for channels, magnification in ((indirect_alpha(), 1.0), (indirect_alpha(), 200.0)):
        for name, node in scene.nodes(channels, STAND, magnification).items():
            if name in labels and node.position is not None:
                labels[name] = node.position
    assert labels
    for name, (x, _, _) in labels.items():  # the bodies and the EM are within the coil's radius of the axis
        assert abs(x) > scene.COIL_RADIUS_M, name
    left = {n: h.kwargs["anchor"] for n, h in api.nodes.items() if h.kind == "add_label" and labels[n][0] < 0}
    right = {n: h.kwargs["anchor"] for n, h in api.nodes.items() if h.kind == "add_label" and labels[n][0] > 0}
    assert all(a.endswith("right") for a in left.values()) and all(a.endswith("left") for a in right.values())  # text runs away from the rig
    assert set(handles) == set(api.nodes)


def test_balls_scene_builds_every_node_it_moves_and_survives_any_sample():
    scene = BallsScene()
    api = FakeSceneApi()
    handles = scene.build(api)
    kinds = {h.kind for h in api.nodes.values()}
    assert {"add_grid", "add_arrows", "add_line_segments", "add_icosphere"} <= kinds
    ghost = api.nodes["/rig/ghost/pm"]
    assert ghost.kind == "add_line_segments"  # a ring, not a coincident translucent sphere (z-fighting)
    for channels in (indirect_alpha(), sample(position__z1=17.6 * MM), sample(), {}, indirect_alpha(position__z1=float("inf"))):
        for magnification in scene.magnifications:
            nodes = scene.nodes(channels, STAND, magnification)
            assert set(nodes) <= set(handles)
            scene.apply(handles, channels, STAND, magnification)
            scene.caption(channels, magnification)


def test_balls_caption_gives_the_gaps_in_mm():
    scene = BallsScene()
    text = scene.caption(indirect_alpha(), 1.0)
    assert "EM-PM gap 12.41 mm" in text and "PM-target gap 9.48 mm" in text and "true scale" in text
    assert "PM-target" not in scene.caption(sample(position__z1=17.6 * MM, gap__em_pm=12.6 * MM), 10.0)


# ------------------------------------------------------------------------------ lamstf scene
LIMIT = {"current_limit_a": 30.0}
BIAS_A = (-14.17, -4.38, 11.47, 11.47, -4.38)  # eq. (11)
LAMSTF_POSE = ("angle/theta_y", "angle/theta_z", "position/x", "position/y", "position/z")


def lamstf_sample(**values: float) -> dict[str, float]:
    channels = {name: float("nan") for name in make_rig("lamstf").info.channel_names}
    channels.update({k.replace("__", "/"): v for k, v in values.items()})
    return channels


def lamstf_readings(theta_y: float, theta_z: float, x: float, y: float, z: float) -> list[float]:
    """The rig's sensor geometry (``twin.rigs.lamstf.sensor_readings``), written out."""
    u = axis_of(theta_y, theta_z)
    a, arm = SENSOR_ARM_M, AXIAL_ARM_M
    return [z + a * u[2], z - a * u[2], y + a * u[1], y - a * u[1], x + arm * (u[0] - 1.0)]


def levitated(**values: float) -> dict[str, float]:
    """Levitated at the bias currents, setpoints 0, the sensors reading the pose exactly (no noise)."""
    channels = lamstf_sample(
        **{f"setpoint__{a}": 0.0 for a in ("theta_y", "theta_z", "x", "y", "z")},
        **{f"current__coil{k}": i for k, i in enumerate(BIAS_A, start=1)},
        angle__theta_y=0.0, angle__theta_z=0.0, position__x=0.0, position__y=0.0, position__z=0.0, fault=0.0, alarm=0.0,
    )
    channels.update({k.replace("__", "/"): v for k, v in values.items()})
    if not any(k.startswith("measured__") for k in values):
        pose = [channels[name] for name in LAMSTF_POSE]
        if all(math.isfinite(v) for v in pose):
            channels.update({f"measured/s{k}": v for k, v in enumerate(lamstf_readings(*pose), start=1)})
    return channels


def rotate(q, v) -> np.ndarray:
    """``v`` turned by the unit quaternion ``q`` (wxyz)."""
    turned = quat_multiply(quat_multiply(q, (0.0, *v)), (q[0], -q[1], -q[2], -q[3]))
    return np.array(turned[1:])


def test_lamstf_coils_sit_on_table_a1s_circle_and_show_the_sign_of_their_current():
    p, scene, api = LamstfParams(), LamstfScene(), FakeSceneApi()
    scene.build(api)
    for k in range(1, 6):
        coil = api.nodes[f"/rig/coils/coil{k}"].kwargs
        angle = math.radians(72.0 * (k - 1))  # coil 1 on +x
        assert coil["position"] == pytest.approx((0.1375 * math.cos(angle), 0.1375 * math.sin(angle), -0.1 - 0.105 / 2))
        assert coil["radius"] == p.coil_outer_radius_m == 0.0825 and coil["height"] == p.coil_height_m == 0.105
        core = api.nodes[f"/rig/coils/coil{k}/core"].kwargs
        assert core["radius"] == 0.038 and core["position"][2] + core["height"] / 2 > coil["height"] / 2  # its top shows
        inner = api.nodes[f"/rig/coils/coil{k}/inner"].kwargs["points"]
        assert np.allclose(np.linalg.norm(inner[..., :2], axis=2), 0.0475)
        label = api.nodes[f"/rig/coils/coil{k}/label"].kwargs
        assert math.hypot(*label["position"][:2]) > coil["radius"]  # beside the coil, not over it
        assert label["anchor"].endswith("left" if math.cos(angle) > 0 else "right")  # runs away from the array
    nodes = scene.nodes(levitated(), LIMIT)
    for k, current in enumerate(BIAS_A, start=1):
        color = nodes[f"/rig/coils/coil{k}"].color
        assert color == signed_current_color(current, 30.0)
        assert (color[2] > color[0]) if current < 0 else (color[0] > color[2])  # blue negative, red positive
        assert nodes[f"/rig/coils/coil{k}/label"].text == f"coil {k}: {current:+.1f} A"
    assert scene.nodes(levitated(), {"current_limit_a": 15.0})["/rig/coils/coil1"].color == signed_current_color(-14.17, 15.0)
    assert scene.nodes(levitated(), {})["/rig/coils/coil1"].color == signed_current_color(-14.17, 30.0)  # the default limit
    grey = scene.nodes(levitated(current__coil3=float("nan")), LIMIT)["/rig/coils/coil3"].color
    assert grey == signed_current_color(0.0, 30.0) and grey[0] == grey[1] == grey[2]


def test_lamstf_element_is_the_core_along_its_axis_with_the_n_pole_marked():
    scene, api = LamstfScene(), FakeSceneApi()
    scene.build(api)
    body = api.nodes["/rig/element/body"].kwargs
    assert body["radius"] == pytest.approx(8.509e-3 / 2) and body["height"] == pytest.approx(50.8e-3)
    assert rotate(body["wxyz"], (0.0, 0.0, 1.0)) == pytest.approx([1.0, 0.0, 0.0])  # viser's cylinder axis onto x-bar
    north = api.nodes["/rig/element/north"].kwargs
    assert north["position"][0] > 0.0 and north["radius"] > body["radius"]  # the +u end, a little proud
    ((start, end),) = api.nodes["/rig/element/moment"].kwargs["points"]
    assert end[0] > start[0] > body["height"] / 2  # magnetized along +u, beyond the N end
    for theta_y, theta_z in ((0.0, 0.0), (3e-3, -2e-3), (-0.05, 0.3)):
        nodes = scene.nodes(levitated(angle__theta_y=theta_y, angle__theta_z=theta_z, position__x=1e-4, position__y=-2e-4, position__z=3e-4), LIMIT)
        element = nodes["/rig/element"]
        assert rotate(element.wxyz, (1.0, 0.0, 0.0)) == pytest.approx(axis_of(theta_y, theta_z), abs=1e-12)
        assert element.position == pytest.approx((1e-4, -2e-4, 3e-4))
    assert rotate(scene.nodes(levitated(angle__theta_y=0.1), LIMIT)["/rig/element"].wxyz, (1.0, 0.0, 0.0))[2] < 0  # pitch up y tips +u down


def test_lamstf_magnifies_the_offsets_about_the_setpoint_and_clamps_them():
    scene = LamstfScene()
    sp = dict(setpoint__theta_y=1e-3, setpoint__theta_z=-2e-3, setpoint__x=0.0, setpoint__y=0.0, setpoint__z=0.1 * MM)
    channels = levitated(**sp, angle__theta_y=1.5e-3, angle__theta_z=-2.2e-3, position__x=10e-6, position__y=-5e-6, position__z=0.1 * MM - 200e-6)
    true = scene.nodes(channels, LIMIT, 1.0)["/rig/element"]
    assert true.position == pytest.approx((10e-6, -5e-6, -100e-6))
    assert rotate(true.wxyz, (1, 0, 0)) == pytest.approx(axis_of(1.5e-3, -2.2e-3), abs=1e-12)
    nodes = scene.nodes(channels, LIMIT, 10.0)
    assert nodes["/rig/element"].position == pytest.approx((100e-6, -50e-6, 0.1 * MM - 2.0 * MM))
    assert rotate(nodes["/rig/element"].wxyz, (1, 0, 0)) == pytest.approx(axis_of(1e-3 + 5e-3, -2e-3 - 2e-3), abs=1e-12)
    ghost = nodes["/rig/ghost"]  # the setpoint is not magnified
    assert ghost.position == pytest.approx((0.0, 0.0, 0.1 * MM))
    assert rotate(ghost.wxyz, (1, 0, 0)) == pytest.approx(axis_of(1e-3, -2e-3), abs=1e-12)
    assert "x10" in scene.caption(channels, 10.0) and "clamped" not in scene.caption(channels, 10.0)
    # x100: 20 mm of z would be drawn, cut to the visible range keeping the direction; the tilt
    # (50 mrad, 20 mrad) is within its range.
    nodes = scene.nodes(channels, LIMIT, 100.0)
    cut = scene.VISIBLE_RANGE_M / 200e-6
    assert nodes["/rig/element"].position == pytest.approx((10e-6 * cut, -5e-6 * cut, 0.1 * MM - scene.VISIBLE_RANGE_M))
    assert rotate(nodes["/rig/element"].wxyz, (1, 0, 0)) == pytest.approx(axis_of(1e-3 + 0.05, -2e-3 - 0.02), abs=1e-12)
    text = scene.caption(channels, 100.0)
    assert "x100" in text and "position clamped" in text and "attitude" not in text
    tilted = levitated(**sp, angle__theta_y=6e-3, angle__theta_z=-2e-3)  # 5 mrad x100: 0.5 rad, cut to the range
    shown = scene.shown(tilted, 100.0)
    assert shown.angles_rad == pytest.approx((1e-3 + scene.VISIBLE_ANGLE_RAD, -2e-3)) and "attitude" in shown.clamped
    drop = levitated(**sp, position__z=0.1 * MM - 3 * MM)  # a 3 mm drop at x10: cut to the range
    assert scene.shown(drop, 10.0).position_m[2] == pytest.approx(0.1 * MM - scene.VISIBLE_RANGE_M)
    far = levitated(**sp, position__z=0.1 * MM - 9 * MM)  # beyond the range: drawn at its true place, not nearer
    assert scene.shown(far, 10.0).position_m[2] == pytest.approx(0.1 * MM - 9 * MM)
    assert scene.shown(far, 1.0).clamped == ()


def test_lamstf_resting_element_is_drawn_on_its_support():
    scene, api = LamstfScene(), FakeSceneApi()
    scene.build(api)
    thickness = api.nodes["/rig/support"].kwargs["dimensions"][2]
    radius = 8.509e-3 / 2
    for setpoint_z in (0.0, 0.5 * MM):
        channels = levitated(position__z=SUPPORT_Z_M, setpoint__z=setpoint_z, alarm=2.0, **{f"current__coil{k}": 0.0 for k in range(1, 6)})
        for magnification in scene.magnifications:
            nodes = scene.nodes(channels, LIMIT, magnification)
            support_top = nodes["/rig/support"].position[2] + thickness / 2
            assert nodes["/rig/element"].position[2] - radius == pytest.approx(support_top, abs=1e-12), magnification
        assert "on its support" in scene.caption(channels, 1.0)
    post = api.nodes["/rig/support/post"].kwargs  # down between the coils, into the base plate
    bottom = api.nodes["/rig/support"].kwargs.get("position", (0, 0, 0))[2] + post["position"][2] - post["height"] / 2
    at_rest = SUPPORT_Z_M - radius - thickness / 2
    base = api.nodes["/rig/base"].kwargs
    assert base["position"][2] - base["height"] / 2 < at_rest + bottom - scene.VISIBLE_RANGE_M
    assert at_rest + bottom < base["position"][2] + base["height"] / 2
    assert post["radius"] < 0.1375 - 0.0825


def test_lamstf_sensor_beams_read_the_pose_and_turn_red_when_lost():
    scene = LamstfScene()
    pose = (2e-3, -1e-3, 30e-6, -20e-6, -50e-6)
    readings = lamstf_readings(*pose)
    noisy = [r + 3e-6 for r in readings]
    channels = levitated(**dict(zip(("angle__theta_y", "angle__theta_z", "position__x", "position__y", "position__z"), pose)),
                         **{f"measured__s{k}": v for k, v in enumerate(noisy, start=1)})
    nodes = scene.nodes(channels, LIMIT, 1.0)
    beams = np.array(nodes["/rig/sensors/beams"].points)
    assert beams.shape == (5, 2, 3) and nodes["/rig/sensors/lost"].points == ()
    a, s = SENSOR_ARM_M, noisy
    assert beams[0, :, 0] == pytest.approx([a, a]) and beams[0, :, 2] == pytest.approx([s[0], s[0]])  # vertical, front: along y at z = s1
    assert beams[1, :, 0] == pytest.approx([-a, -a]) and beams[1, :, 2] == pytest.approx([s[1], s[1]])
    assert beams[2, :, 1] == pytest.approx([s[2], s[2]]) and beams[2, 0, 2] != beams[2, 1, 2]  # horizontal: along z at y = s3
    assert beams[3, :, 1] == pytest.approx([s[3], s[3]])
    assert beams[4, :, 0] == pytest.approx([AXIAL_ARM_M + s[4]] * 2)  # axial: at the end face
    # Magnified, a beam stays on the drawn element: the drawn pose's reading plus the magnified error.
    shown = scene.shown(channels, 10.0)
    drawn = lamstf_readings(*shown.angles_rad, *shown.position_m)
    assert shown.beams_m == pytest.approx([d + 10 * 3e-6 for d in drawn], abs=1e-12)
    lost = scene.nodes(levitated(fault=2.0 + 16.0), LIMIT)
    assert len(lost["/rig/sensors/lost"].points) == 2 and len(lost["/rig/sensors/beams"].points) == 3
    assert lost["/rig/sensors/lost"].points[0][0][0] == pytest.approx(-a)  # sensor 2, the rear station
    assert "sensors 2, 5 lost" in scene.caption(levitated(fault=18.0), 1.0)
    assert "element lost" in scene.caption(levitated(fault=32.0, position__z=SUPPORT_Z_M, alarm=2.0), 1.0)
    assert "sensor 1 lost" in scene.caption(levitated(fault=1.0), 1.0)


def test_lamstf_caption_gives_the_offsets_in_um_and_mrad():
    scene = LamstfScene()
    text = scene.caption(levitated(position__z=-780.26e-6, angle__theta_y=-0.0111e-3, angle__theta_z=0.0082e-3), 1.0)
    assert "z -780.3 µm" in text and "pitch -0.011 mrad" in text and "yaw +0.008 mrad" in text and "true scale" in text
    assert "z +1.200 mm" in scene.caption(levitated(position__z=1.7e-3, setpoint__z=0.5e-3), 1.0)
    assert "z +0.0 µm" in scene.caption(levitated(position__z=-1e-9), 1.0)  # no "-0.0"
    assert "no element" in scene.caption(lamstf_sample(), 10.0)


def test_lamstf_scene_builds_every_node_it_moves_and_survives_any_sample():
    scene = LamstfScene()
    api = FakeSceneApi()
    handles = scene.build(api)
    assert api.nodes["/rig/ghost/outline"].kind == "add_line_segments"  # an outline, not a coincident mesh
    inf, nan = float("inf"), float("nan")
    samples = (
        levitated(), lamstf_sample(), {}, levitated(position__z=inf), levitated(angle__theta_y=nan), levitated(setpoint__z=nan),
        levitated(current__coil2=nan, fault=nan, alarm=nan), lamstf_sample(setpoint__z=0.0), levitated(measured__s1=nan),
    )
    for channels in samples:
        for params in (LIMIT, {}, {"current_limit_a": nan}, {"current_limit_a": 0.0}):
            for magnification in scene.magnifications:
                nodes = scene.nodes(channels, params, magnification)
                assert set(nodes) <= set(handles)
                scene.apply(handles, channels, params, magnification)
                assert isinstance(scene.caption(channels, magnification), str)
    poses = [v for h in api.nodes.values() for k, v in h.assigned.items() if k in ("position", "wxyz", "points")]
    assert poses and all(np.all(np.isfinite(v)) for v in poses)
    assert not scene.nodes(lamstf_sample(), LIMIT)["/rig/element"].visible
    assert not scene.nodes(levitated(setpoint__x=nan), LIMIT)["/rig/ghost"].visible
    assert scene.nodes(levitated(setpoint__x=nan), LIMIT)["/rig/element"].visible
    assert not scene.nodes(levitated(position__y=inf), LIMIT)["/rig/sensors/beams"].points  # no pose, no beams
    # An axis without a setpoint is drawn as it is.
    assert scene.shown(levitated(setpoint__x=nan, position__x=1e-4), 100.0).position_m[0] == pytest.approx(1e-4)


def test_lamstf_scene_is_registered_with_its_cameras():
    assert isinstance(SCENES["lamstf"](), LamstfScene)
    scene = scene_for("lamstf")
    cameras = scene.cameras()
    assert list(cameras) == ["front", "side", "top", "close-up"]
    position, look_at = cameras["close-up"]
    assert np.linalg.norm(np.subtract(position, look_at)) < 0.2 and abs(look_at[2]) < 0.01  # at the element
    position, look_at = cameras["side"]
    assert abs(position[0] - look_at[0]) < 1e-12 and position[1] < look_at[1]  # square on the x-z plane, from -y
    assert scene.magnifications[0] == 1.0 and 1000.0 in scene.magnifications


# --------------------------------------------------------------------------- in a real browser
def scene_canvas(page):
    """The 3D view's canvas: the largest one on the page."""
    canvases = page.locator("canvas")
    sizes = [(box["width"] * box["height"] if (box := canvases.nth(i).bounding_box()) else 0.0, i) for i in range(canvases.count())]
    return canvases.nth(max(sizes)[1])


def canvas_image(page) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(scene_canvas(page).screenshot())).convert("RGB")).astype(int)


def red_pixels(image: np.ndarray) -> int:
    """Pixels of the PM's red (200, 60, 60), lit or shaded."""
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    return int(((r > 120) & (r > 2 * g) & (r > 2 * b)).sum())


def test_balls_scene_in_chromium_single_and_indirect(browser):
    from playwright.sync_api import expect

    from tests.service import ServiceProcess

    ARTIFACTS.mkdir(exist_ok=True)
    with ServiceProcess(twin_id="scenes", dashboard=True) as served:
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        try:
            page.goto(served.viser_url)
            expect(page.get_by_text("Connected", exact=True)).to_be_visible(timeout=30_000)
            # Headless chromium renders WebGL in software, and viser says so in a notice that
            # would cover the top-left of the view: not part of the scene, hidden here.
            page.add_style_tag(content=".mantine-Notification-root { display: none !important; }")
            for mode in ("single", "indirect"):
                if mode != "single":
                    assert served.request("PUT", "/twin/mode", {"mode": mode})[0] == 200
                    assert wait_until(lambda: np.isfinite(served.get("/twin/state")["channels"].get("position/z2") or np.nan), 10)
                assert wait_until(lambda: red_pixels(canvas_image(page)) > 400, 30), f"{mode}: the PM is not drawn"
                time.sleep(2.0)  # the bodies settle at their setpoints (the target leaves its stand)
                image = canvas_image(page)
                assert float((np.abs(image - image[0, 0]).sum(axis=2) > 30).mean()) > 0.05, f"{mode}: the 3D canvas looks blank"
                page.screenshot(path=str(ARTIFACTS / f"scene-balls-{mode}.png"))
        finally:
            page.close()
