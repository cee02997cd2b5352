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
from web.scenes import (
    SCENES,
    BallsScene,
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
