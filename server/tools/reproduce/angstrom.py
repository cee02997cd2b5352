"""The Angstrom Stage paper, reproduced: its items for ``maglev-twin reproduce``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from server.tools.reproduce.angstrom_scan import (
    angstrom_fig7,
    angstrom_fig7_damping,
    angstrom_fitted_gaps,
    angstrom_scan_fitted,
    b_xx,
    fitted_null_gaps,
)
from server.tools.reproduce.items import CALIBRATED, CONSISTENCY, NOT_REPRODUCIBLE, Item, save_figure, verdict_of
from server.tools.reproduce.jobs import Task

# The reproduction's own choices. The paper's numbers are twin.rigs.angstrom.paper's, imported where
# used, as the rig is: importing this module loads no numba.
NOISE_TOLERANCE = 0.25
"""Relative, on the noise: the paper says 'about 0.05 nm'."""
STEP_TOLERANCE = 0.3
"""Relative, on each step: what is left of the noise through 1 Hz over the 0.5 s averaged."""
FILTER_START_TICKS = 3 * 743
"""~3 s of ticks dropped before the noise's deviation: the 1 Hz filter's start-up."""
LEVEL_TICKS = 370
"""~0.5 s of ticks at each step's end averaged into its level."""


def angstrom_items(out: Path, quick: bool) -> list[Item]:
    """Eqs. (2)-(5), Figs. 4-5 and the scan of Figs. 7-8 with its b_xx readings."""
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
    items += _angstrom_fig4_5(out)
    scan, ends = angstrom_fig7(out)
    return [*items, scan, angstrom_fig7_damping(*ends), angstrom_fitted_gaps(out, scan.data["i_a6_end_a"])]


def angstrom_fig9_items(out: Path, quick: bool) -> list[Item]:
    """Fig. 9, a task of its own: its record (300 s at 22.3 kHz) is the rig's longest run."""
    return _angstrom_fig9(out, 60.0 if quick else 300.0)


ANGSTROM_TASKS = (Task(angstrom_items), Task(angstrom_fig9_items), Task(angstrom_scan_fitted))
"""The paper's items in report order, in independent tasks (``server.tools.reproduce.jobs``)."""


def _angstrom_fig4_5(out: Path) -> list[Item]:
    """Figs. 4-5: each diagonal entry of B as the stage moves from plus to minus full scale in its
    axis, nominal gaps; Fig. 4 marks the paper's two b_xx values (Fig. 7's text, at the scan's
    ends) and draws b_xx with the null gaps fitted to them (``fitted_null_gaps``)."""
    from twin.rigs.angstrom import TRAVEL_M, TRAVEL_RAD, model, paper

    items = []
    fitted = model.nominal_gaps() + fitted_null_gaps()["both"]
    marks = ((paper.SCAN_START_M, paper.SCAN_DAMPING_START_N_S_M), (paper.SCAN_END_M, paper.SCAN_DAMPING_END_N_S_M))
    for key, first, travel, unit, label in (("fig-4", 0, TRAVEL_M, "um", "translational"), ("fig-5", 3, TRAVEL_RAD, "urad", "rotational")):
        displacement = np.linspace(-travel, travel, 41)
        curves = {}
        for k, axis in zip(range(first, first + 3), ("x", "y", "z")):
            poses = np.zeros((len(displacement), 6))
            poses[:, k] = displacement
            curves[axis if first == 0 else f"th{axis}"] = np.array([model.damping_matrix(q)[k, k] for q in poses])
        units = "N s/m" if first == 0 else "N m s/rad"
        b_xx_fitted = np.array([b_xx(q, fitted) for q in displacement])

        def draw(ax, d=displacement, c=curves, un=unit, lb=label, uu=units, fk=key, fit=b_xx_fitted) -> None:
            for a in c:
                ax.semilogy(d * 1e6, c[a], label=f"b_{a}{a}, nominal gaps")
            if fk == "fig-4":
                ax.semilogy(d * 1e6, fit, "--", label="b_xx, null gaps fitted to the paper's two values (calibrated)")
                ax.semilogy([x * 1e6 for x, _ in marks], [b for _, b in marks], "ko", label="the paper: b_xx at the scan's ends (Fig. 7)")
            ax.set_xlabel(f"displacement along the axis [{un}]")
            ax.set_ylabel(f"damping [{uu}]")
            ax.set_title(f"Angstrom Stage: damping as the stage moves, {lb} (Fig. {fk[-1]})"
                         + ("" if fk == "fig-4" else ": the paper prints no values"), fontsize=9)
            ax.legend(fontsize=7)

        columns = {f"displacement_{'m' if first == 0 else 'rad'}": displacement, **{f"b_{a}{a}": v for a, v in curves.items()}}
        if first == 0:
            columns["b_xx_fitted_gaps"] = b_xx_fitted
        figure = save_figure(out, f"angstrom-{key.replace('-', '')}", draw, columns)
        ranges = ", ".join(f"b_{a}{a} {v.min():.3g}..{v.max():.3g}" for a, v in curves.items())
        items.append(Item("angstrom", key, f"Fig. {key[-1]}: damping over the {label} travel", "curves (not in the text)",
                          f"{ranges} {units} over +-{travel * 1e6:g} {unit}", "-", "-", NOT_REPRODUCIBLE,
                          "the figure's curves are not in the text; the twin's are drawn"
                          + ("; the rotational travel (+-300 urad) is the twin's choice (twin.rigs.angstrom.TRAVEL_RAD)" if first else
                             ", with the paper's two b_xx values (Fig. 7's text) marked"),
                          figure=figure))
    return items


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
    figure = save_figure(out, "angstrom-fig9", lambda ax: (
        ax.plot(t, x * 1e9, label=f"x through {paper.MEASUREMENT_BANDWIDTH_HZ:g} Hz"),
        [ax.axhline(k * step_nm, color="k", ls=":", lw=0.8, label=f"the paper's {step_nm:g} nm steps" if k == 1 else None) for k in range(1, 5)],
        ax.set_xlabel("time [s]"), ax.set_ylabel(f"x through {paper.MEASUREMENT_BANDWIDTH_HZ:g} Hz [nm]"),
        ax.set_title(f"Angstrom Stage: {step_nm:g} nm steps at {paper.STEP_BANDWIDTH_HZ:g} Hz bandwidth (Fig. 9; the paper's noise: "
                     f"about {noise_nm:g} nm)", fontsize=9), ax.legend(fontsize=7)),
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
