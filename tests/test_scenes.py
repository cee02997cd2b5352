"""Rig scenes: the pure part (node states, colours, magnification, forces, arrows) without a
browser, then the balls scene drawn by Debian's chromium against ``maglev-twin serve``."""

from __future__ import annotations

import io
import itertools
import math

import numpy as np
import pytest

from tests.browser import WAIT_MS, WAIT_S, blank_page, element_png, save_screenshot, wait_until
from tests.scene_doubles import FakeHandle, FakeSceneApi
from twin import make_rig
from twin.rigs.angstrom import ACTUATOR_ERROR_PATTERN, PROBE_ERROR_PATTERN
from twin.rigs.angstrom import CHANNELS as ANGSTROM_CHANNELS
from twin.rigs.angstrom import model as angstrom_model
from twin.rigs.balls import BallsParams
from twin.rigs.lamstf import AXIAL_ARM_M, SENSOR_ARM_M, SUPPORT_Z_M
from twin.rigs.lamstf.model import LamstfParams, axis_of
from web.scenes import (
    SCENES,
    AngstromScene,
    BallsScene,
    LamstfScene,
    NodeState,
    RigScene,
    apply_nodes,
    current_color,
    scene_for,
    signed_current_color,
)
from web.scenes.angstrom import platen_attitude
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
        assert 1.0 in scene.magnifications and all(m >= 1.0 for m in scene.magnifications)  # the truth is always offered
        cameras = scene.cameras()
        assert next(iter(cameras)) == "front" and {"side", "close-up"} <= set(cameras)
        for position, look_at in cameras.values():
            assert np.linalg.norm(np.subtract(position, look_at)) > 0.02  # outside viser's near plane
    assert isinstance(scene_for("balls"), BallsScene)
    assert isinstance(scene_for("lamstf"), LamstfScene)
    assert isinstance(scene_for("angstrom"), AngstromScene)
    # Rigs whose motion shows at true scale start there; the Angstrom Stage's nm would not.
    assert scene_for("balls").magnifications[0] == scene_for("lamstf").magnifications[0] == 1.0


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


def exercise(scene, api, handles, samples, params_list) -> None:
    """Every sample, with every params, at every magnification: the scene moves only nodes it
    built, always has a caption, and every pose it assigns is finite."""
    for channels in samples:
        for params in params_list:
            for magnification in scene.magnifications:
                nodes = scene.nodes(channels, params, magnification)
                assert set(nodes) <= set(handles)
                scene.apply(handles, channels, params, magnification)
                assert isinstance(scene.caption(channels, magnification), str)
    poses = [v for h in api.nodes.values() for k, v in h.assigned.items() if k in ("position", "wxyz", "points")]
    assert poses and all(np.all(np.isfinite(v)) for v in poses)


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
    exercise(scene, api, handles, samples, (LIMIT, {}, {"current_limit_a": nan}, {"current_limit_a": 0.0}))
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
    assert list(cameras) == ["front", "array", "side", "top", "close-up"]
    position, look_at = cameras["front"]  # the default frames the levitated element (at z = 0), not the whole array
    assert np.linalg.norm(np.subtract(position, look_at)) < 0.3 and abs(look_at[2]) < 0.02
    position, look_at = cameras["close-up"]
    assert np.linalg.norm(np.subtract(position, look_at)) < 0.2 and abs(look_at[2]) < 0.01  # at the element
    position, look_at = cameras["side"]
    assert abs(position[0] - look_at[0]) < 1e-12 and position[1] < look_at[1]  # square on the x-z plane, from -y
    assert scene.magnifications[0] == 1.0 and 1000.0 in scene.magnifications


# ---------------------------------------------------------------------------- angstrom scene
ANGSTROM_LIMIT = {"current_limit_a": 1.0}
ANGSTROM_POSE = ("position/x", "position/y", "position/z", "angle/theta_x", "angle/theta_y", "angle/theta_z")
ANGSTROM_AXES = ("x", "y", "z", "theta_x", "theta_y", "theta_z")


def angstrom_sample(**values: float) -> dict[str, float]:
    channels = {spec.name: float("nan") for spec in ANGSTROM_CHANNELS}
    channels.update({k.replace("__", "/"): v for k, v in values.items()})
    return channels


def angstrom_pose(pose, setpoint=None, **values: float) -> dict[str, float]:
    """Held at ``pose`` (x, y, z m; theta_x..z rad), setpoints ``setpoint`` (None: velocity mode),
    every actuator at 0.3 A and every probe reading its nominal 100 um."""
    channels = angstrom_sample(
        **{f"current__a{k}": 0.3 for k in range(1, 13)}, **{f"measured__c{k}": 100e-6 for k in range(1, 7)}, fault=0.0, alarm=0.0,
    )
    channels.update(dict(zip(ANGSTROM_POSE, pose)))
    if setpoint is not None:
        channels.update({f"setpoint/{a}": v for a, v in zip(ANGSTROM_AXES, setpoint)})
    channels.update({k.replace("__", "/"): v for k, v in values.items()})
    return channels


def held(**values: float) -> dict[str, float]:
    return angstrom_pose((0.0,) * 6, (0.0,) * 6, **values)


def drawn_gaps(scene: AngstromScene, channels, params, magnification: float) -> np.ndarray:
    """(18,) each element's gap as drawn: its drawn null gap minus the drawn platen's closure."""
    shown = scene.shown(channels, magnification)
    points, normals = angstrom_model.points(), angstrom_model.normals()
    moved = np.array(shown.position_m) + np.array([rotate(shown.wxyz, p) for p in points]) - points
    return scene.gap_scale(magnification) * scene.null_gaps(params) - np.einsum("kj,kj->k", normals, moved)


def test_angstrom_actuators_and_probes_face_the_platen_across_their_gaps():
    scene, api = AngstromScene(), FakeSceneApi()
    scene.build(api)
    k = scene.gap_scale(scene.magnifications[0])
    assert k == 50.0
    half = np.array(angstrom_model.PLATEN_SIZE_M) / 2
    for element in angstrom_model.ELEMENTS:
        p, n = np.array(element.point_m), np.array(element.normal)
        pad = element.name.startswith("a")
        node = api.nodes[f"/rig/{'actuators' if pad else 'probes'}/{element.name}"]
        depth = scene.PAD_DEPTH_M if pad else scene.PROBE_LENGTH_M
        assert element.nominal_gap_m == (300e-6 if pad else 100e-6)
        # Local z (a box's depth, a cylinder's axis) along the normal: the face towards the platen.
        assert rotate(node.kwargs["wxyz"], (0.0, 0.0, 1.0)) == pytest.approx(n, abs=1e-12)
        face = np.array(node.kwargs["position"]) - 0.5 * depth * n
        assert face == pytest.approx(p + k * element.nominal_gap_m * n, abs=1e-12)  # across the drawn gap from its point
        u, v = rotate(node.kwargs["wxyz"], (1.0, 0.0, 0.0)), rotate(node.kwargs["wxyz"], (0.0, 1.0, 0.0))
        if pad:
            assert node.kind == "add_box" and node.kwargs["dimensions"] == pytest.approx((0.06, 0.025, depth))
            corners = [p + a * 0.03 * u + b * 0.0125 * v for a in (-1, 1) for b in (-1, 1)]
        else:
            assert node.kind == "add_cylinder" and node.kwargs["radius"] == 0.01
            corners = [p + 0.01 * (a * u + b * v) for a, b in ((1, 0), (-1, 0), (0, 1), (0, -1))]
        assert all(np.all(np.abs(c) <= half + 1e-12) for c in corners), element.name  # its footprint on the platen's face
        assert api.nodes[f"{node.name}/label"].kwargs["text"] == element.name
    # No two footprints on a face overlap (sampled).
    footprints = {}
    for element in angstrom_model.ELEMENTS:
        node = api.nodes[f"/rig/{'actuators' if element.name.startswith('a') else 'probes'}/{element.name}"]
        u, v = rotate(node.kwargs["wxyz"], (1.0, 0.0, 0.0)), rotate(node.kwargs["wxyz"], (0.0, 1.0, 0.0))
        footprints[element.name] = (np.array(element.point_m), u, v, element.normal)

    def inside(name: str, q: np.ndarray) -> bool:
        p, u, v, _ = footprints[name]
        a, b = float((q - p) @ u), float((q - p) @ v)
        return (abs(a) < 0.03 and abs(b) < 0.0125) if name.startswith("a") else math.hypot(a, b) < 0.01

    for name, (p, u, v, n) in footprints.items():
        samples = [p + a * u + b * v for a in np.linspace(-0.03, 0.03, 13) for b in np.linspace(-0.0125, 0.0125, 6)] if name.startswith("a") else \
            [p + 0.01 * (math.cos(t) * u + math.sin(t) * v) for t in np.linspace(0, 2 * math.pi, 24)] + [p]
        for other, (_, _, _, m) in footprints.items():
            if other != name and m == n:
                assert not any(inside(other, q) for q in samples), (name, other)
    # True scale: the true gaps; with the plant's null-gap errors, where the plant has its faces.
    nodes = scene.nodes(held(), ANGSTROM_LIMIT, 1.0)
    p, n = np.array(angstrom_model.ELEMENTS[6].point_m), np.array(angstrom_model.ELEMENTS[6].normal)  # a7, under the platen
    assert nodes["/rig/actuators/a7"].position == pytest.approx(p + (300e-6 + 0.5 * scene.PAD_DEPTH_M) * n, abs=1e-12)
    errors = {"actuator_null_gap_error_m": 20e-6, "probe_null_gap_error_m": -10e-6}
    nodes = scene.nodes(held(), errors, 1e4)
    true_null = angstrom_model.nominal_gaps() + np.concatenate([20e-6 * ACTUATOR_ERROR_PATTERN, -10e-6 * PROBE_ERROR_PATTERN])
    for i, element in enumerate(angstrom_model.ELEMENTS):
        pad = element.name.startswith("a")
        position = nodes[f"/rig/{'actuators' if pad else 'probes'}/{element.name}"].position
        depth = scene.PAD_DEPTH_M if pad else scene.PROBE_LENGTH_M
        assert position == pytest.approx(np.array(element.point_m) + (50 * true_null[i] + 0.5 * depth) * np.array(element.normal), abs=1e-12)
    # The bottom plate is under the bottom pads' faces (no coplanar faces), the frame 30 x 30 x 20 cm.
    base = api.nodes["/rig/frame/base"].kwargs
    assert base["position"][2] + base["dimensions"][2] / 2 < -(0.04 + 50 * 330e-6)
    assert base["position"][2] - base["dimensions"][2] / 2 == pytest.approx(-0.10)
    outline = api.nodes["/rig/frame/outline"].kwargs["points"]
    assert outline.shape == (12, 2, 3) and np.abs(outline).max(axis=(0, 1)) == pytest.approx([0.15, 0.15, 0.10])


def test_angstrom_actuator_colours_follow_their_currents():
    scene = AngstromScene()
    currents = {f"current__a{k}": 0.1 * (k - 1) for k in range(1, 13)}  # 0 .. 1.1 A
    nodes = scene.nodes(held(**currents), ANGSTROM_LIMIT)
    reds = []
    for k in range(1, 13):
        color = nodes[f"/rig/actuators/a{k}"].color
        assert color == current_color(0.1 * (k - 1), 1.0)
        reds.append(color[0] - color[2])
    assert reds == sorted(reds) and reds[0] < 0 < reds[-1]  # blue at 0 A through to red at the limit
    assert nodes["/rig/actuators/a12"].color == nodes["/rig/actuators/a11"].color  # saturates beyond the limit
    assert scene.nodes(held(**currents), {"current_limit_a": 2.0})["/rig/actuators/a6"].color == current_color(0.5, 2.0)
    assert scene.nodes(held(**currents), {})["/rig/actuators/a6"].color == current_color(0.5, 1.0)  # the default limit
    assert scene.nodes(held(**currents), {"current_limit_a": float("nan")})["/rig/actuators/a6"].color == current_color(0.5, 1.0)
    grey = scene.nodes(held(current__a4=float("nan")), ANGSTROM_LIMIT)["/rig/actuators/a4"].color
    assert grey == scene.COLORS["absent"] and grey[0] == grey[1] == grey[2]  # no current known: neither blue nor red


def test_angstrom_platen_is_posed_rz_ry_rx_at_true_scale():
    scene, api = AngstromScene(), FakeSceneApi()
    scene.build(api)
    assert api.nodes["/rig/platen"].kwargs["dimensions"] == (0.17, 0.17, 0.08)
    for angles in ((0.0, 0.0, 0.0), (2e-4, -1e-4, 3e-4), (0.3, -0.2, 0.5)):
        q = platen_attitude(*angles)
        for v in ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.3, -0.4, 0.5)):
            assert rotate(q, v) == pytest.approx(angstrom_model.rotation(np.array(angles)) @ v, abs=1e-12)
    pose = (1e-6, -2e-6, 3e-6, 2e-4, -1e-4, 3e-4)
    nodes = scene.nodes(angstrom_pose(pose, (0.0,) * 6), ANGSTROM_LIMIT, 1.0)
    assert nodes["/rig/platen"].position == pytest.approx(pose[:3], abs=1e-15)
    assert rotate(nodes["/rig/platen"].wxyz, (0.0, 0.0, 1.0)) == pytest.approx(angstrom_model.rotation(np.array(pose[3:])) @ (0, 0, 1), abs=1e-12)
    assert drawn_gaps(scene, angstrom_pose(pose, (0.0,) * 6), {}, 1.0) == pytest.approx(angstrom_model.gaps(np.array(pose)), abs=1e-12)
    assert nodes["/rig/platen"].color == scene.COLORS["platen"]


def test_angstrom_magnifies_the_offsets_about_the_setpoint_and_clamps_them():
    scene = AngstromScene()
    setpoint = (10e-6, -5e-6, 2e-6, 0.0, 50e-6, -100e-6)
    error = (50e-9, 0.0, -20e-9, 0.0, 0.5e-6, 0.0)
    channels = angstrom_pose(tuple(s + e for s, e in zip(setpoint, error)), setpoint)
    sp_q = platen_attitude(*setpoint[3:])

    def turned(q) -> np.ndarray:  # the drawn rotation from the setpoint attitude, rad
        return np.array(rotvec_from_quat(quat_multiply(q, (sp_q[0], -sp_q[1], -sp_q[2], -sp_q[3]))))

    nodes = scene.nodes(channels, ANGSTROM_LIMIT, 1e4)
    assert nodes["/rig/platen"].position == pytest.approx((10e-6 + 0.5e-3, -5e-6, 2e-6 - 0.2e-3), abs=1e-12)
    true_turn = turned(platen_attitude(*(s + e for s, e in zip(setpoint[3:], error[3:]))))
    assert turned(nodes["/rig/platen"].wxyz) == pytest.approx(1e4 * true_turn, abs=1e-9)  # 5 mrad about y
    ghost = nodes["/rig/ghost"]  # the setpoint is not magnified
    assert ghost.position == pytest.approx(setpoint[:3]) and ghost.wxyz == pytest.approx(sp_q)
    text = scene.caption(channels, 1e4)
    assert "x10000" in text and "gaps x50" in text and "clamped" not in text
    # x100000: 5 mm of x would be drawn, cut to 2 mm keeping the direction; 50 mrad cut to 10 mrad.
    limit_m, limit_rad = scene.limits(1e5)
    assert (limit_m, limit_rad) == pytest.approx((2e-3, 10e-3))
    shown = scene.shown(channels, 1e5)
    assert np.subtract(shown.position_m, setpoint[:3]) == pytest.approx((2e-3, 0.0, -0.8e-3), abs=1e-12)
    assert turned(shown.wxyz) == pytest.approx(true_turn / np.abs(true_turn).max() * 10e-3, abs=1e-9)
    assert shown.clamped == ("position", "attitude")
    assert "position and attitude clamped" in scene.caption(channels, 1e5)
    # x1 is the truth: nothing magnified, the true gaps.
    shown = scene.shown(channels, 1.0)
    assert shown.position_m == pytest.approx(tuple(s + e for s, e in zip(setpoint[:3], error[:3])), abs=1e-15)
    assert shown.gap_scale == 1.0 and shown.clamped == () and "true scale" in scene.caption(channels, 1.0)
    assert "10 mm = 1 µm offset" in scene.nodes(channels, ANGSTROM_LIMIT, 1e4)["/rig/ruler/label"].text
    assert scene.nodes(channels, ANGSTROM_LIMIT, 1.0)["/rig/ruler/label"].text == "10 mm"


def test_angstrom_drawn_platen_never_meets_the_drawn_frame():
    # Setpoints at the travel's corners, errors of 100 um and 600 urad the other way (beyond the
    # travel), the null gaps at their extremes: every drawn film keeps over a quarter of its
    # drawn null gap, the platen's corners stay in the drawn cavity.
    scene = AngstromScene()
    corners = np.array(angstrom_model.PLATEN_SIZE_M) / 2 * np.array(list(itertools.product((-1, 1), repeat=3)))
    rng = np.random.default_rng(3)
    for params in ({}, {"actuator_null_gap_error_m": 30e-6, "probe_null_gap_error_m": 20e-6},
                   {"actuator_null_gap_error_m": -30e-6, "probe_null_gap_error_m": -20e-6}):
        for magnification in scene.magnifications:
            if magnification == 1.0:
                continue
            k = scene.gap_scale(magnification)
            cavity = np.array(scene.cavity_size(magnification)) / 2
            for signs in itertools.product((-1.0, 1.0), repeat=6):
                setpoint = rng.choice((-1.0, 1.0), 6) * (50e-6, 50e-6, 50e-6, 300e-6, 300e-6, 300e-6)
                pose = setpoint - np.array(signs) * (100e-6, 100e-6, 100e-6, 600e-6, 600e-6, 600e-6)
                channels = angstrom_pose(tuple(pose), tuple(setpoint))
                gaps = drawn_gaps(scene, channels, params, magnification)
                assert np.all(gaps > 0.25 * k * scene.null_gaps(params)), (magnification, signs)
                shown = scene.shown(channels, magnification)
                drawn = np.array(shown.position_m) + np.array([rotate(shown.wxyz, c) for c in corners])
                assert np.all(np.abs(drawn) < cavity)
    # Velocity mode: no setpoints, magnified about the nominal pose, within the same bounds.
    far = angstrom_pose((50e-6, -50e-6, 50e-6, 3e-4, -3e-4, 3e-4), None)
    assert np.all(drawn_gaps(scene, far, {}, 1e4) > 0.25 * 50 * angstrom_model.nominal_gaps())


def test_angstrom_velocity_mode_is_magnified_about_the_nominal_pose():
    scene = AngstromScene()
    channels = angstrom_pose((100e-9, 0.0, -50e-9, 0.0, 0.0, 0.2e-6), None, mode=1.0)
    nodes = scene.nodes(channels, ANGSTROM_LIMIT, 1e4)
    assert nodes["/rig/platen"].position == pytest.approx((1e-3, 0.0, -0.5e-3), abs=1e-12)
    assert rotvec_from_quat(nodes["/rig/platen"].wxyz) == pytest.approx((0.0, 0.0, 2e-3), abs=1e-12)
    assert not nodes["/rig/ghost"].visible and nodes["/rig/platen"].visible
    text = scene.caption(channels, 1e4)
    assert "from nominal: x +100.0 nm" in text and "about the nominal pose" in text
    assert scene.shown(angstrom_pose((5e-6, 0.0, 0.0, 0.0, 0.0, 0.0), None), 1e4).clamped == ("position",)  # 50 mm: cut to 2 mm


def test_angstrom_probes_and_gauges_show_the_gaps():
    scene, api = AngstromScene(), FakeSceneApi()
    scene.build(api)
    channels = held(measured__c1=100e-6, measured__c2=80e-6, measured__c3=150e-6, measured__c5=float("nan"))
    nodes = scene.nodes(channels, ANGSTROM_LIMIT)
    bars = np.array(nodes["/rig/gauges/bars"].points)
    assert bars.shape == (4, 2, 3)  # c1, c2, c4, c6; c3 is at its range's end, c5 absent
    assert bars[:, 0, 0] == pytest.approx([scene.gauge_x(k) for k in (1, 2, 4, 6)])
    heights = bars[:, 1, 2] - bars[:, 0, 2]
    assert heights == pytest.approx([40e-3, 32e-3, 40e-3, 40e-3])  # 400 m per m: 100 um is 40 mm
    (bar,) = nodes["/rig/gauges/at_range"].points
    assert bar[0][0] == pytest.approx(scene.gauge_x(3)) and bar[1][2] - bar[0][2] == pytest.approx(60e-3)
    assert nodes["/rig/probes/c3"].color == scene.COLORS["at_range"] and nodes["/rig/probes/c1"].color == scene.COLORS["probe"]
    nominal = api.nodes["/rig/gauges/nominal"].kwargs["points"]
    assert nominal[0, 0, 2] - scene.GAUGE_ORIGIN_M[2] == pytest.approx(40e-3)
    assert api.nodes["/rig/gauges/marks/nominal"].kwargs["text"] == "100 µm"
    assert not scene.nodes(held(measured__c3=100e-6), ANGSTROM_LIMIT)["/rig/gauges/at_range"].points
    assert scene.gauge_x(6) - 0.01 > 0.15  # beside the frame


def test_angstrom_caption_gives_the_offsets_in_nm_and_urad_and_the_touchdown():
    scene = AngstromScene()
    setpoint = (1e-6, 0.0, 0.0, 0.0, 0.0, 10e-6)
    channels = angstrom_pose((1e-6 + 0.4e-9, -2.5e-6, 3e-9, 0.01e-6, -0.002e-6, 10e-6), setpoint)
    text = scene.caption(channels, 1.0)
    assert "from setpoint: x +0.4 nm, y -2.500 µm, z +3.0 nm" in text
    assert "θx +0.010 µrad, θy -0.002 µrad, θz +0.000 µrad" in text and "true scale" in text
    assert "x +0.0 nm" in scene.caption(held(position__x=-1e-12), 1.0)  # no "-0.0"
    assert "touchdown" in scene.caption(held(fault=1.0), 1e4) and "touchdown" not in scene.caption(held(), 1e4)
    assert scene.nodes(held(fault=1.0), ANGSTROM_LIMIT)["/rig/platen"].color == scene.COLORS["touchdown"]
    assert "current limited" in scene.caption(held(alarm=1.0), 1.0) and "probe at range" in scene.caption(held(alarm=2.0), 1.0)
    assert "no platen" in scene.caption(angstrom_sample(), 1e4)


def test_angstrom_scene_builds_every_node_it_moves_and_survives_any_sample():
    scene, api = AngstromScene(), FakeSceneApi()
    handles = scene.build(api)
    assert api.nodes["/rig/ghost"].kind == "add_line_segments"  # an outline, not a coincident mesh
    inf, nan = float("inf"), float("nan")
    samples = (
        held(), angstrom_sample(), {}, held(position__z=inf), held(angle__theta_y=nan), held(setpoint__z=nan), held(fault=nan, alarm=nan),
        held(current__a2=nan, measured__c4=nan), angstrom_sample(setpoint__x=0.0), held(measured__c1=-1.0), held(angle__theta_x=1e3),
    )
    exercise(scene, api, handles, samples, (ANGSTROM_LIMIT, {}, {"current_limit_a": nan}, {"current_limit_a": 0.0}, {"actuator_null_gap_error_m": nan}))
    assert not scene.nodes(angstrom_sample(), ANGSTROM_LIMIT)["/rig/platen"].visible
    assert not scene.nodes(held(setpoint__y=nan), ANGSTROM_LIMIT)["/rig/ghost"].visible
    assert scene.nodes(held(setpoint__y=nan), ANGSTROM_LIMIT)["/rig/platen"].visible
    # A still stage: nothing assigned the second time.
    scene.apply(handles, held(), ANGSTROM_LIMIT, 1e4)
    for h in api.nodes.values():
        h.assigned.clear()
    scene.apply(handles, held(), ANGSTROM_LIMIT, 1e4)
    assert not any(h.assigned for h in api.nodes.values())


def test_angstrom_scene_is_registered_with_its_cameras():
    assert isinstance(SCENES["angstrom"](), AngstromScene)
    scene = scene_for("angstrom")
    assert isinstance(scene, AngstromScene)
    cameras = scene.cameras()
    assert list(cameras) == ["front", "side", "top", "close-up"]
    position, look_at = cameras["close-up"]
    assert np.linalg.norm(np.subtract(position, look_at)) < 0.2 and look_at[1] == pytest.approx(-0.085)  # at the -y face
    position, look_at = cameras["side"]
    assert abs(position[1] - look_at[1]) < 1e-12 and position[0] < -0.15  # square on the y-z plane, from -x
    position, _ = cameras["front"]
    assert position[1] < -0.15 and position[2] > 0.1  # from the front, above the frame
    # The default shows nm-sized motion (100 nm as 1 mm); x1, the truth, is offered.
    assert scene.magnifications[0] == 1e4 and {1.0, 1e3, 1e5} <= set(scene.magnifications)


# --------------------------------------------------------------------------- in a real browser
def scene_canvas(page):
    """The 3D view's canvas: the largest one on the page."""
    canvases = page.locator("canvas")
    sizes = [(box["width"] * box["height"] if (box := canvases.nth(i).bounding_box()) else 0.0, i) for i in range(canvases.count())]
    return canvases.nth(max(sizes)[1])


def canvas_image(page) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(element_png(page, scene_canvas(page)))).convert("RGB")).astype(int)


def red_pixels(image: np.ndarray) -> int:
    """Pixels of the PM's red (200, 60, 60), lit or shaded."""
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    return int(((r > 120) & (r > 2 * g) & (r > 2 * b)).sum())


def settled(served, mode: str, within_m: float = 0.5 * MM) -> bool:
    """The bodies of ``mode`` are at their setpoints (within ``within_m``), the target off its stand."""
    state = served.get("/twin/state")
    channels = state["channels"]
    axes = ("z1",) if mode == "single" else ("z1", "z2")
    near = all(abs((channels.get(f"position/{a}") or np.nan) - (channels.get(f"setpoint/{a}") or np.nan)) < within_m for a in axes)
    return near and "target_on_stand" not in state["alarms"]


def test_balls_scene_in_chromium_single_and_indirect(browser):
    from playwright.sync_api import expect

    from tests.service import ServiceProcess

    with ServiceProcess(twin_id="scenes", dashboard=True, full_scene=True) as served, blank_page(browser, viewport={"width": 1280, "height": 800}) as page:
        page.goto(served.viser_url)
        expect(page.get_by_text("Connected", exact=True)).to_be_visible(timeout=WAIT_MS)
        # Headless chromium renders WebGL in software, and viser says so in a notice that
        # would cover the top-left of the view: not part of the scene, hidden here.
        page.add_style_tag(content=".mantine-Notification-root { display: none !important; }")
        for mode in ("single", "indirect"):
            if mode != "single":
                assert served.request("PUT", "/twin/mode", {"mode": mode})[0] == 200
                assert wait_until(lambda: np.isfinite(served.get("/twin/state")["channels"].get("position/z2") or np.nan), WAIT_S)
            assert wait_until(lambda: red_pixels(canvas_image(page)) > 400, WAIT_S), f"{mode}: the PM is not drawn"
            # the bodies settle at their setpoints (the target leaves its stand): waited for in the
            # twin, however long the loaded machine makes it take
            assert wait_until(lambda mode=mode: settled(served, mode), WAIT_S), served.get("/twin/state")
            image = canvas_image(page)
            assert float((np.abs(image - image[0, 0]).sum(axis=2) > 30).mean()) > 0.05, f"{mode}: the 3D canvas looks blank"
            save_screenshot(page, f"scene-balls-{mode}.png")
