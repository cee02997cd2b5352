"""analyze on the balls rig: the structural loops give today's poles where the point is physical,
and a point that is not an equilibrium or lies outside the rig's limits is refused, naming why."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from twin import ConflictError, Simulator, make_rig
from twin.analysis import analyze, checked_operating_point, linearize
from twin.rig import OperatingPoint
from twin.rigs.balls import BallsRig


def poles(report, key):
    return np.sort_complex(np.array([complex(re, im) for re, im in report[key]]))


# Poles printed by `analyze` before the structural analysis (finite difference of the tick, the
# z = 0 memory blurred to -1.05e4 rad/s and dropped here); indirect then ran at I0 = 0.40 A as
# typed, now at the derived 0.39987 A.
BEFORE = {
    "single": {"closed": [-49.03 - 11.25j, -49.03 + 11.25j], "sampled": [-632.2, -80.26, -39.78]},
    "indirect": {
        "closed": [-97.91, -27.73 - 24.8j, -27.73 + 24.8j, -19.4],
        "sampled": [-813.8, -399.4, -239.4, -24.04 - 26.46j, -24.04 + 26.46j, -16.88],
    },
}


@pytest.mark.parametrize("mode", ["single", "indirect"])
def test_structural_poles_are_the_ones_analyze_gave_before(mode):
    sim = Simulator(make_rig("balls"), settings={"mode": mode})
    report = analyze(sim.rig, sim.settings)
    for key, name in (("closed_loop_poles", "closed"), ("sampled_closed_loop_poles", "sampled")):
        expected = np.sort_complex(np.array(BEFORE[mode][name], dtype=complex))
        got = poles(report, key)
        assert len(got) == len(expected)
        tolerance = 1e-3 if mode == "single" else 1e-2  # indirect: a slightly different point
        np.testing.assert_allclose(got, expected, rtol=tolerance, atol=0.05)
    assert report["equilibrium_residual"] < 1e-9


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "server", "analyze", "--rig", "balls", *args], capture_output=True, text=True, timeout=120)


def test_a_pm_inside_the_pole_face_is_refused_naming_the_limit():
    result = run_cli("--set", "gains.k1=20")  # eq. (3)'s stable root is 2.99 mm, inside the EM
    assert result.returncode != 0 and "Traceback" not in result.stderr
    assert "operating_point" in result.stderr and "pole face" in result.stderr and "2.991 mm" in result.stderr
    assert result.stdout == ""


def test_indirect_i0_is_derived_so_an_i0_without_equilibrium_cannot_be_set():
    result = run_cli("--set", "mode=indirect", "--set", "gains.i0=0")
    assert result.returncode != 0 and "Traceback" not in result.stderr
    assert "gains.i0" in result.stderr and "derived" in result.stderr


def test_analyze_json_keeps_its_shape():
    result = run_cli("--set", "mode=indirect", "--json")
    report = json.loads(result.stdout)
    assert {"rig", "operating_point", "gains", "open_loop_poles", "closed_loop_poles"} <= set(report)
    assert report["controller_order"] == 0 and report["computational_delay_s"] == 0.0


class OffEquilibrium(BallsRig):
    """A rig double whose solver returns a point 1 mm away from the equilibrium."""

    def operating_point(self, settings):
        point = super().operating_point(settings)
        return OperatingPoint(point.state + np.array([1e-3, 0.0, 0.0, 0.0]), point.inputs)


def test_a_point_that_is_not_an_equilibrium_is_refused_with_its_residual():
    rig = OffEquilibrium()
    sim = Simulator(rig)
    with pytest.raises(ConflictError) as caught:
        checked_operating_point(rig, sim.settings)
    assert caught.value.field == "operating_point" and "not an equilibrium" in caught.value.message
    assert "dv1/dt" in caught.value.message
    with pytest.raises(ConflictError):
        linearize(rig, sim.settings)


def test_an_amplifier_beyond_its_range_is_refused():
    sim = Simulator(make_rig("balls"), settings={"params.current_limit_a": 0.25})  # the PM needs 0.30 A
    with pytest.raises(ConflictError) as caught:
        analyze(sim.rig, sim.settings)
    assert "amplifier range" in caught.value.message


@pytest.mark.parametrize("rig_name", ["balls", "lamstf", "angstrom"])
def test_every_default_design_is_stable_and_modes_without_one_say_why(rig_name):
    """``design_stability``, which answers every design-changing command: each mode's default
    design holds its plant; a mode with no design of the twin's (external, off, open loop) is
    not analysed and says why, instead of a verdict."""
    from twin.analysis import design_stability
    from twin.commands import SetMode, apply_command, default_settings

    rig = make_rig(rig_name)
    for mode in rig.info.modes:
        settings = apply_command(rig, default_settings(rig), SetMode(mode.name))
        stability = design_stability(rig, settings)
        if stability["stable"] is None:
            assert stability["text"].startswith("not analysed: mode") and stability["largest_real_part_1_s"] is None
        else:
            assert stability["stable"] is True and stability["largest_real_part_1_s"] < 0, (mode.name, stability)
            assert stability["loop"] == ("continuous" if rig_name == "angstrom" else "sampled")
