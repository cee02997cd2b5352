"""The Angstrom Stage paper, reproduced: its items for ``maglev-twin reproduce``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from server.tools.reproduce.items import CALIBRATED, CONSISTENCY, DIFFERS, NOT_REPRODUCIBLE, Item, save_figure, verdict_of

# The reproduction's own choices. The paper's numbers are twin.rigs.angstrom.paper's, imported where
# used, as the rig is: importing this module loads no numba.
SETTLE_S = 3.0
"""Position control at the scan's start before the scan."""
SCAN_SPEED_TOLERANCE = 1e-2
"""Relative, on the scan's fitted speed: the open loop's accuracy (the paper gives no error)."""
SCAN_DAMPING_TOLERANCE = 1e-2
"""Relative, on b_xx at the scan's ends."""
NOISE_TOLERANCE = 0.25
"""Relative, on the noise: the paper says 'about 0.05 nm'."""
STEP_TOLERANCE = 0.3
"""Relative, on each step: what is left of the noise through 1 Hz over the 0.5 s averaged."""
FILTER_START_TICKS = 3 * 743
"""~3 s of ticks dropped before the noise's deviation: the 1 Hz filter's start-up."""
LEVEL_TICKS = 370
"""~0.5 s of ticks at each step's end averaged into its level."""


def angstrom_items(out: Path, quick: bool) -> list[Item]:
    from twin.rigs.angstrom import model, paper

    items = []
    b_c, b_a = model.probe_damping_constant(), model.pad_damping_constant()
    values = [(b_c, paper.PROBE_DAMPING_CONSTANT_N_S_M2, "b_c [N s m^2]"), (b_a, paper.PAD_DAMPING_CONSTANT_N_S_M2, "b_a [N s m^2]"),
              (b_c / paper.PROBE_GAP_CUBED_M3, paper.PROBE_DAMPING_N_S_M, f"B_c at {paper.PROBE_GAP_M * 1e6:g} um [N s/m]"),
              (b_a / paper.ACTUATOR_GAP_CUBED_M3, paper.PAD_DAMPING_N_S_M, f"B_a at {paper.ACTUATOR_GAP_M * 1e6:g} um [N s/m]")]
    checks = [(t, p, paper.TWO_DIGITS_TOLERANCE) for t, p, _ in values]
    items.append(Item("angstrom", "dampers", "Eqs. (2)-(5): damping constants", ", ".join(f"{n} {p:.2g}" for _, p, n in values),
                      ", ".join(f"{t:.4g}" for t, _, _ in values), f"largest {max(abs(t / p - 1) for t, p, _ in checks):.2%}",
                      f"{paper.TWO_DIGITS_TOLERANCE * 100:g} %", verdict_of(checks), "the paper's own formulas, eqs. (2)-(5), evaluated again; "
                      "it rounds to two digits", checks=checks, kind=CONSISTENCY))
    from twin.rigs.angstrom import TRAVEL_M, TRAVEL_RAD

    # Figs. 4-5: each diagonal entry as the stage moves from plus to minus full scale in its axis.
    for key, first, travel, scale, unit, label in (("fig-4", 0, TRAVEL_M, 1e6, "um", "translational"),
                                                   ("fig-5", 3, TRAVEL_RAD, 1e6, "urad", "rotational")):
        displacement = np.linspace(-travel, travel, 41)
        curves = {}
        for k, axis in zip(range(first, first + 3), ("x", "y", "z")):
            pose = np.zeros(6)
            column = []
            for q in displacement:
                pose[:] = 0.0
                pose[k] = q
                column.append(model.damping_matrix(pose)[k, k])
            curves[axis if first == 0 else f"th{axis}"] = np.array(column)
        units = "N s/m" if first == 0 else "N m s/rad"
        figure = save_figure(out, f"angstrom-{key.replace('-', '')}", lambda ax, d=displacement, c=curves, sc=scale, un=unit, lb=label, uu=units, fk=key: (
                         [ax.semilogy(d * sc, c[a], label=f"b_{a}{a}") for a in c], ax.set_xlabel(f"displacement along the axis [{un}]"),
                         ax.set_ylabel(f"damping [{uu}]"), ax.set_title(f"Angstrom Stage: damping as the stage moves, {lb} (Fig. {fk[-1]})"), ax.legend()),
                         {f"displacement_{'m' if first == 0 else 'rad'}": displacement, **{f"b_{a}{a}": v for a, v in curves.items()}})
        ranges = ", ".join(f"b_{a}{a} {v.min():.3g}..{v.max():.3g}" for a, v in curves.items())
        items.append(Item("angstrom", key, f"Fig. {key[-1]}: damping over the {label} travel", "curves (not in the text)",
                          f"{ranges} {units} over +-{travel * scale:g} {unit}", "-", "-", NOT_REPRODUCIBLE,
                          "the figure's curves are not in the text; the twin's are drawn"
                          + ("; the rotational travel (+-300 urad) is the twin's choice (twin.rigs.angstrom.TRAVEL_RAD)" if first else ""),
                          figure=figure))
    scan, ends = _angstrom_fig7(out)
    items += [scan, *_angstrom_fig9(out, 60.0 if quick else 300.0), _angstrom_fig7_damping(*ends)]
    return items


SCAN_GAP_ERRORS = {"params.actuator_null_gap_error_m": 1e-6, "params.probe_null_gap_error_m": 0.5e-6}
"""Choice: the null-gap errors of the scan run beside the nominal one (1 um on the actuators' 300 um,
0.5 um on the probes' 100 um: machining tolerances; the paper names the cause, Fig. 8, not the sizes)."""


def _scan(settings: dict) -> tuple[np.ndarray, np.ndarray]:
    """Figs. 7-8's open-loop scan under ``settings``: (t in s from its start, x in m)."""
    from twin import Simulator, make_rig
    from twin.rigs.angstrom import paper

    duration = round((paper.SCAN_START_M - paper.SCAN_END_M) / -paper.SCAN_VELOCITY_M_S, 6)  # s: 22.5
    sim = Simulator(make_rig("angstrom"), settings={"mode": "position", "setpoint.x": paper.SCAN_START_M, **settings})
    sim.run_for(SETTLE_S)
    sim.submit_settings({"mode": "velocity", "setpoint.v_x": paper.SCAN_VELOCITY_M_S})
    block = sim.run_for(duration)
    return block.t_s - block.t_s[0], block.column("position/x")


def _angstrom_fig7(out: Path) -> tuple[Item, tuple[float, float]]:
    """Figs. 7-8: the open-loop scan at -2 um/s from x = +25 to -20 um, its speed and its
    deviation from the best-fit line, with the nominal model (exact: what is left is the 12-bit
    DAC's quantization) and with null-gap errors (the paper's cause); also b_xx (N s/m) at the
    scan's two ends."""
    from twin.rigs.angstrom import paper

    t, x = _scan({})
    slope, offset = np.polyfit(t, x, 1)
    deviation = x - (slope * t + offset)
    t_e, x_e = _scan(SCAN_GAP_ERRORS)
    deviation_e = x_e - np.polyval(np.polyfit(t_e, x_e, 1), t_e)
    um, nm = 1e6, 1e9
    errors = f"null gaps off by {SCAN_GAP_ERRORS['params.actuator_null_gap_error_m'] * um:g} um (actuators), " \
             f"{SCAN_GAP_ERRORS['params.probe_null_gap_error_m'] * um:g} um (probes)"
    scan = f"{paper.SCAN_VELOCITY_M_S * um:g} um/s scan, {paper.SCAN_START_M * um:+g} to {paper.SCAN_END_M * um:g} um"
    figure = save_figure(out, "angstrom-fig7-8", lambda axes: (
        axes[0].plot(t, x * um, label="nominal model"), axes[0].plot(t_e, x_e * um, "--", label=errors),
        axes[0].set_ylabel("x [um]"), axes[0].set_title(f"Angstrom Stage: {scan} (Fig. 7)", fontsize=9), axes[0].legend(fontsize=7),
        axes[1].plot(t, deviation * nm, label="nominal model: the 12-bit DAC's quantization"),
        axes[1].plot(t_e, deviation_e * nm, "--", label=errors),
        [axes[1].axhline(v * paper.SCAN_MAX_ERROR_M * nm, color="k", ls=":", lw=0.8) for v in (-1, 1)],
        axes[1].set_xlabel("time [s]"), axes[1].set_ylabel("from the best-fit line [nm]"),
        axes[1].set_title(f"Fig. 8: the deviation (dotted: the paper's {paper.SCAN_MAX_ERROR_M * nm:g} nm)", fontsize=9),
        axes[1].legend(fontsize=7)),
        {"t_s": t, "x_m": x, "deviation_m": deviation, "x_gap_errors_m": x_e, "deviation_gap_errors_m": deviation_e}, panels=2)
    speed = -paper.SCAN_VELOCITY_M_S
    checks = [(-slope, speed, SCAN_SPEED_TOLERANCE)]
    within = np.abs(deviation).max() < paper.SCAN_MAX_ERROR_M
    item = Item("angstrom", "fig-7", "Fig. 7-8: constant-velocity scan",
                f"{paper.SCAN_VELOCITY_M_S * um:g} um/s; the error from the best-fit line < {paper.SCAN_MAX_ERROR_M * nm:g} nm, "
                "a repeatable pattern from null gaps that differed from nominal",
                f"{slope * 1e6:.4f} um/s; {np.abs(deviation).max() * nm:.1f} nm with the nominal model (its only error: the 12-bit "
                f"DAC's quantization); with {errors}: {np.abs(deviation_e).max() * nm:.1f} nm in a smooth pattern",
                f"{(-slope / speed - 1):+.2%}", f"{SCAN_SPEED_TOLERANCE * 100:g} %, {paper.SCAN_MAX_ERROR_M * nm:g} nm",
                verdict_of(checks) if within else DIFFERS,
                "the nominal model's deviation is not the paper's mechanism: the gap errors are; those chosen here give more than "
                f"{paper.SCAN_MAX_ERROR_M * nm:g} nm, so the paper's fitted gaps were closer than that", figure=figure, checks=checks)
    return item, (_b_xx(x[0]), _b_xx(x[-1]))


def _b_xx(x_m: float) -> float:
    """b_xx (N s/m) with the platen at ``x_m`` along x, every gap nominal (Appendix)."""
    from twin.rigs.angstrom import model

    return float(model.damping_matrix(np.array([x_m, 0, 0, 0, 0, 0.0]))[0, 0])


def _angstrom_fig7_damping(start: float, end: float) -> Item:
    """Fig. 7's text: b_xx (N s/m) at the scan's start and end, from the nominal gaps, and the
    two readings of the end's value: the same model over a symmetric stroke, or other gaps."""
    from scipy.optimize import brentq

    from twin.rigs.angstrom import paper

    paper_start, paper_end = paper.SCAN_DAMPING_START_N_S_M, paper.SCAN_DAMPING_END_N_S_M
    symmetric_m = -paper.SCAN_START_M
    symmetric = _b_xx(symmetric_m)
    reached_m = brentq(lambda x: _b_xx(x) - paper_end, 2 * symmetric_m, paper.SCAN_END_M)
    checks = [(start, paper_start, SCAN_DAMPING_TOLERANCE)]
    um = 1e6
    return Item("angstrom", "fig-7-damping", "Fig. 7: b_xx at the scan's ends", f"{paper_start:,.0f} -> {paper_end:,.0f} N s/m",
                f"nominal gaps: {start:,.0f} at {paper.SCAN_START_M * um:+g} um -> {end:,.0f} at the printed end {paper.SCAN_END_M * um:g} um; "
                f"over a symmetric stroke, at {symmetric_m * um:g} um: {symmetric:,.0f} ({symmetric / paper_end - 1:+.1%}); "
                f"the printed {paper_end:,.0f} falls at {reached_m * um:.2f} um",
                f"{start / paper_start - 1:+.1%}, {end / paper_end - 1:+.1%} at the printed end",
                f"{SCAN_DAMPING_TOLERANCE * 100:g} %", DIFFERS,
                "the start matches; the end does not follow from the nominal gaps at -20 um. Two readings: the end value is "
                f"the same model's at a symmetric +-{paper.SCAN_START_M * um:g} um stroke (within {abs(symmetric / paper_end - 1):.1%}), or "
                "the gaps differed from nominal (the paper says they did, Fig. 8), which would need fitted probe and actuator null "
                "gaps (not done here)", checks=checks)


def _angstrom_fig9(out: Path, record_s: float) -> list[Item]:
    """Fig. 9: 0.5 nm steps at 5 Hz, and the noise through the paper's 1 Hz filter over a
    ``record_s`` record at rest: on y, where the probe noise was calibrated (agreement proves
    nothing), and on x, the axis of the steps, which that calibration predicts."""
    from twin import Simulator, make_rig
    from twin.rigs.angstrom import paper
    from twin.rigs.angstrom import through_1_hz as one_hz

    sim = Simulator(make_rig("angstrom"), seed=3, settings={"mode": "position"})
    sim.run_for(1.0)
    quiet = sim.run_for(record_s)
    sigma = float(one_hz(quiet.column("position/y"))[FILTER_START_TICKS:].std())
    sigma_x = float(one_hz(quiet.column("position/x"))[FILTER_START_TICKS:].std())
    blocks = []
    for k in range(1, 5):
        sim.submit_settings({"setpoint.x": paper.STEP_M * k})
        blocks.append(sim.run_for(2.0))
    t = np.concatenate([b.t_s for b in blocks]) - blocks[0].t_s[0]
    x = one_hz(np.concatenate([b.column("position/x") for b in blocks]))
    levels = [x[(k + 1) * len(blocks[0]) - LEVEL_TICKS:(k + 1) * len(blocks[0])].mean() for k in range(4)]
    steps = np.diff(levels)
    step_nm, noise_nm = paper.STEP_M * 1e9, paper.NOISE_STD_M * 1e9
    figure = save_figure(out, "angstrom-fig9", lambda ax: (ax.plot(t, x * 1e9), ax.set_xlabel("time [s]"), ax.set_ylabel("x through 1 Hz [nm]"),
                     ax.set_title(f"Angstrom Stage: {step_nm:g} nm steps at {paper.STEP_BANDWIDTH_HZ:g} Hz bandwidth (Fig. 9)")),
                     {"t_s": t, "x_1hz_m": x})
    steps_checked = [(float(v), paper.STEP_M, STEP_TOLERANCE) for v in steps]
    noise = f"noise {NOISE_TOLERANCE * 100:g} % ('about')"
    title = f"Fig. 9: {step_nm:g} nm steps at {paper.STEP_BANDWIDTH_HZ:g} Hz bandwidth"
    noise_title = f"Fig. 9: the noise through {paper.MEASUREMENT_BANDWIDTH_HZ:g} Hz"
    return [
        Item("angstrom", "fig-9", title, f"{step_nm:g} nm steps", f"steps {', '.join(f'{v * 1e9:.2f}' for v in steps)} nm", "-",
             f"steps {STEP_TOLERANCE * 100:g} %", verdict_of(steps_checked), figure=figure, checks=steps_checked),
        Item("angstrom", "fig-9-noise-y", f"{noise_title} on y (calibrated there)", f"about {noise_nm:g} nm",
             f"{sigma * 1e9:.3f} nm (y, read by one probe)", f"{sigma / paper.NOISE_STD_M - 1:+.0%}", noise,
             verdict_of([(sigma, paper.NOISE_STD_M, NOISE_TOLERANCE)]),
             f"the probe noise (params.probe_noise_std_m, 4.2 nm per sample) was derived from the paper's {noise_nm:g} nm on this axis",
             checks=[(sigma, paper.NOISE_STD_M, NOISE_TOLERANCE)], kind=CALIBRATED),
        Item("angstrom", "fig-9-noise-x", f"{noise_title} on x, the steps' axis (predicted by the calibration on y)", f"about {noise_nm:g} nm",
             f"{sigma_x * 1e9:.3f} nm (x, read by two probes)", f"{sigma_x / paper.NOISE_STD_M - 1:+.0%}", noise,
             verdict_of([(sigma_x, paper.NOISE_STD_M, NOISE_TOLERANCE)]),
             "the noise calibrated on y predicts less on x, which two probes average (1/sqrt(2) in the noise); the paper states one "
             "number for the stage", checks=[(sigma_x, paper.NOISE_STD_M, NOISE_TOLERANCE)]),
    ]
