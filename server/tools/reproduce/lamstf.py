"""The LAMSTF paper, reproduced: its items for ``maglev-twin reproduce``.

The paper's numbers are ``twin.rigs.lamstf.paper``'s; the tolerances and the Fig. 5 run here
that are not the paper's are this tool's choices, named below.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from server.tools.reproduce.items import DIFFERS, NOT_REPRODUCIBLE, REPRODUCES, Item, save_figure, verdict_of

TABLE_4_RTOL = 5e-3
"""Choice: Table 4's poles within 0.5 % (frequency and damping), to allow for the paper's unstated
details of its coupled model."""
FIG_5_PULSES = {
    "theta_y": ("angle/theta_y", "torque/theta_y", 2e-4, 1e3, "mrad"), "theta_z": ("angle/theta_z", "torque/theta_z", 2e-4, 1e3, "mrad"),
    "x": ("position/x", "force/x", 0.02, 1e6, "um"), "y": ("position/y", "force/y", 0.02, 1e6, "um"), "z": ("position/z", "force/z", 0.02, 1e6, "um"),
}
"""Choice: per axis (its channel, the disturbance, its size in N or N m, plot scale and unit):
20 mN on each translation and 0.2 mN m on each angle (a few mrad: linear), each alone (Fig. 3's
sizes are not in the text)."""
FIG_5_PULSE_S = 0.3
"""Choice: each pulse lasts 0.3 s (its decay shows the rise and the overshoot)."""
FIG_5_SETTLE_S, FIG_5_RUN_S = 0.1, 0.6
"""Choice: 0.1 s levitated before the pulse, then 0.6 s recorded (the pulse and its decay)."""
FIG_5_RISE_FRACTION = 0.9
"""Rise time: to 90 % of the deflection held at the end of the pulse."""


def _percent(rtol: float) -> str:
    return f"{rtol * 100:g} %"


def _largest(checks: list[tuple[float, float, float]], digits: int) -> str:
    return f"largest {max(abs(t / p - 1) for t, p, _ in checks):.{digits}%}"


def _table_a2() -> Item:
    from twin.rigs.lamstf.model import LamstfParams, bias_currents, fields_at
    from twin.rigs.lamstf.paper import TABLE_A2_BIAS_FIELDS, TABLES_A2_1_RTOL

    a2 = TABLE_A2_BIAS_FIELDS
    fields = fields_at(bias_currents(LamstfParams()))
    checks = [(fields[k], v, TABLES_A2_1_RTOL) for k, v in a2.items()]
    return Item("lamstf", "table-a2", "Table A2: bias fields and gradients", ", ".join(f"B_{k} {v:.5g}" for k, v in a2.items()),
                ", ".join(f"{fields[k]:.5g}" for k in a2), _largest(checks, 2), _percent(TABLES_A2_1_RTOL),
                verdict_of(checks), "standard gravity: Table A2 fits g = 9.8137", checks=checks)


def assigned(twin: np.ndarray, paper: np.ndarray) -> list[int]:
    """For each paper row, the twin row it is matched to: all at once, one to one, least total
    relative distance (``scipy.optimize.linear_sum_assignment``), not each to its nearest."""
    from scipy.optimize import linear_sum_assignment

    twin, paper = np.asarray(twin), np.asarray(paper)
    scale = np.maximum(np.abs(paper), 1e-12)
    cost = np.abs(twin[None, :, ...] - paper[:, None, ...]) / scale[:, None, ...]
    if cost.ndim == 3:  # rows of several columns (frequency, damping): the sum of their relative distances
        cost = cost.sum(axis=2)
    rows, columns = linear_sum_assignment(cost)
    return [int(c) for _, c in sorted(zip(rows, columns))]


def _complex_text(value: complex) -> str:
    value = complex(value)
    if abs(value.imag) < 1e-9:
        return f"{value.real:.4f}"
    return f"{value.real:.4f}{value.imag:+.4f}i"


def _table_1(open_loop_poles: np.ndarray) -> Item:
    from twin.rigs.lamstf.paper import TABLE_1_EIGENVALUES_1_S, TABLES_A2_1_RTOL

    table1 = np.array(TABLE_1_EIGENVALUES_1_S, complex)
    poles = np.asarray(open_loop_poles, complex)
    match = poles[assigned(poles, table1)]
    checks = [(complex(t), complex(p), TABLES_A2_1_RTOL) for t, p in zip(match, table1)]
    return Item("lamstf", "table-1", "Table 1: open-loop eigenvalues (1/s, complex)", ", ".join(_complex_text(v) for v in table1),
                ", ".join(_complex_text(t) for t, _, _ in checks), _largest(checks, 3) + " of |eigenvalue|",
                _percent(TABLES_A2_1_RTOL) + " of |eigenvalue|, real and imaginary parts both", verdict_of(checks),
                "each printed eigenvalue matched one to one to the twin's, compared as complex numbers (a stiffness of the "
                "wrong sign moves a pole from the real to the imaginary axis and fails)", checks=checks)


def _table_4(closed_loop_poles: np.ndarray) -> Item:
    from twin.rigs.lamstf import frequency_damping
    from twin.rigs.lamstf.paper import TABLE_4_FREQUENCY_DAMPING

    table4 = np.array(TABLE_4_FREQUENCY_DAMPING)
    poles = np.asarray(closed_loop_poles, complex)
    # A pair is two poles of one frequency and damping: Table 4 lists the pairs once and the real poles each.
    got = np.array(frequency_damping(poles))
    match = got[assigned(got, table4)]
    checks = [check for (f, z), (tf, tz) in zip(table4, match) for check in ((tf, f, TABLE_4_RTOL), (tz, z, TABLE_4_RTOL))]
    return Item("lamstf", "table-4", "Table 4: closed-loop poles, 75 rad/s, 0.707, roll-off 750 rad/s (frequency/damping)",
                ", ".join(f"{f:g}/{z:.3f}" for f, z in table4), ", ".join(f"{f:.2f}/{z:.3f}" for f, z in match),
                _largest(checks, 2), _percent(TABLE_4_RTOL), verdict_of(checks),
                f"all {len(table4)} rows, each matched to one twin pole pair or real pole, one to one (linear_sum_assignment)", checks=checks)


def _table_3() -> Item:
    from twin.rigs.lamstf import AXES
    from twin.rigs.lamstf.model import LamstfParams, design_gains
    from twin.rigs.lamstf.paper import DESIGN_OMEGA_RAD_S, DESIGN_ZETA

    p_gain, r_gain = design_gains(LamstfParams(), DESIGN_OMEGA_RAD_S, DESIGN_ZETA)
    return Item("lamstf", "table-3", "Table 3: position and rate gains of the example design (75 rad/s, 0.707)",
                "the table's values are not in the text",
                "; ".join(f"{a}: P {p:.4g}, R {r:.4g}" for a, p, r in zip(AXES, p_gain, r_gain)) + " (N/m and N s/m; N m/rad and N m s/rad for the angles)",
                "-", "-", NOT_REPRODUCIBLE, "the twin's gains from eqs. (30)-(34); Table 4's poles, which follow from them, reproduce")


def _coupled_poles(omega: float, zeta: float) -> list[complex]:
    """The twin's pitch/x poles for one row of Table 2 (the loops closed independently, then the
    coupled system analysed, pure PD): the closed-loop poles the design does not place exactly,
    upper half plane, by frequency, highest first. A real pole in the right half plane is among them."""
    from twin.rigs.lamstf.model import LamstfParams, closed_loop_matrix, design_gains

    params = LamstfParams()
    poles = np.linalg.eigvals(closed_loop_matrix(params, *design_gains(params, omega, zeta), roll_off_rad_s=None))
    placed = complex(-zeta * omega, omega * np.sqrt(max(0.0, 1 - zeta**2)))
    coupled = [p for p in poles if p.imag >= -1e-9 and abs(p - placed) > 1e-6 * omega]
    return sorted(coupled, key=abs, reverse=True)


def _pole_text(pole: complex) -> str:
    """``76.820/0.690`` (frequency rad/s / damping); an unstable real pole as ``+16.836 (RHP)``."""
    if pole.real > 0 and abs(pole.imag) < 1e-9:
        return f"+{pole.real:.3f} (real, right half plane)"
    return f"{abs(pole):.3f}/{-pole.real / abs(pole):.3f}"


def _table_2(out: Path) -> Item:
    from twin.rigs.lamstf.paper import DESIGN_OMEGA_RAD_S, DESIGN_ZETA, TABLE_2_COUPLED_POLES

    table2 = TABLE_2_COUPLED_POLES
    twin_poles = [_coupled_poles(row.design_omega_rad_s, row.design_zeta) for row in table2]
    with open(out / "lamstf-table2.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["omega_rad_s", "zeta", "paper_1_rad_s", "paper_damping_1", "paper_2_rad_s", "paper_damping_2",
                         "twin_poles (re+im j, 1/s)", "twin_max_real_1_s"])
        for row, poles in zip(table2, twin_poles):
            writer.writerow([*row, " ".join(f"{p.real:.4f}{p.imag:+.4f}j" for p in poles), max(p.real for p in poles)])
    design = next(i for i, row in enumerate(table2) if (row.design_omega_rad_s, row.design_zeta) == (DESIGN_OMEGA_RAD_S, DESIGN_ZETA))
    paper, twin = table2[design], twin_poles[design]
    unstable = [(row, poles) for row, poles in zip(table2, twin_poles) if max(p.real for p in poles) > 0]
    return Item("lamstf", "table-2", "Table 2: coupled pitch/x poles (frequency rad/s / damping)",
                "; ".join(f"{r.design_omega_rad_s:g}/{r.design_zeta:g}: {r.coupled_1_rad_s}/{r.damping_1:.3f}, {r.coupled_2_rad_s}/{r.damping_2:.3f}"
                          for r in table2),
                "; ".join(f"{r.design_omega_rad_s:g}/{r.design_zeta:g}: {', '.join(_pole_text(p) for p in poles)}" for r, poles in zip(table2, twin_poles)),
                f"at 75 rad/s {abs(twin[0]) / paper.coupled_1_rad_s - 1:+.1%}, {abs(twin[-1]) / paper.coupled_2_rad_s - 1:+.1%}", "0.5 %", DIFFERS,
                "eq. (27) with the paper's own K B_xz = v M B_xz gives these; the printed values follow with v M left out of "
                "the coupling term (tests/test_lamstf_model.py). The trend holds: coupling matters below 75 rad/s. "
                + (f"At {', '.join(f'{r.design_omega_rad_s:g} rad/s' for r, _ in unstable)} the twin's coupled loop is unstable "
                   "(a real pole in the right half plane), where the paper prints two stable poles. " if unstable else "")
                + "All rows, every pole: lamstf-table2.csv")


def _pulse_response(mode: str, channel: str, disturbance: str, size: float) -> np.ndarray:
    """``channel`` per 1 ms sample from the levitated operating point through a pulse of
    ``size`` (N or N m) on ``disturbance``, in ``mode``."""
    from twin import Simulator, make_rig
    from twin.commands import command_from_dict

    sim = Simulator(make_rig("lamstf"), settings={"mode": mode, "params.sensor_noise": False})
    sim._state = sim.rig.steady_state(sim.rig.operating_point(sim.settings), sim.settings)
    sim.run_for(FIG_5_SETTLE_S)
    sim.submit(command_from_dict({"disturbance": {disturbance: size, "duration_s": FIG_5_PULSE_S}}))
    return sim.run_for(FIG_5_RUN_S).column(channel)


def _rise_and_overshoot(response: np.ndarray, pulse_ticks: int) -> tuple[int, float]:
    """(rise time in ms to ``FIG_5_RISE_FRACTION`` of the deflection held at the pulse's end,
    overshoot beyond it as a fraction) over the pulse."""
    held = response[pulse_ticks - 1]
    during = np.abs(response[:pulse_ticks])
    return int(np.argmax(during >= FIG_5_RISE_FRACTION * abs(held))), float(during.max() / abs(held) - 1)


def _design_pulse_response(t: np.ndarray, pulse_ticks: int) -> np.ndarray:
    """The paper's design target, a 2nd-order loop at its 75 rad/s and 0.707, through the pulse:
    per unit of the deflection it settles to (the paper prints no response to mark)."""
    from scipy.signal import lsim

    from twin.rigs.lamstf.paper import DESIGN_OMEGA_RAD_S as w
    from twin.rigs.lamstf.paper import DESIGN_ZETA as zeta

    pulse = (np.arange(len(t)) < pulse_ticks).astype(float)
    return lsim(([w**2], [1.0, 2 * zeta * w, w**2]), pulse, t)[1]


def _fig_5(out: Path) -> Item:
    from twin.rigs.lamstf.paper import DESIGN_OMEGA_RAD_S, DESIGN_ZETA, FIG_5_CLAIM

    modes = ("digital", "analog")
    responses = {(axis, mode): _pulse_response(mode, channel, disturbance, size)
                 for axis, (channel, disturbance, size, _, _) in FIG_5_PULSES.items() for mode in modes}
    t = np.arange(len(responses["z", "digital"])) * 1e-3
    pulse_ticks = round(FIG_5_PULSE_S * 1e3)
    shapes = {key: _rise_and_overshoot(r, pulse_ticks) for key, r in responses.items()}
    design = _design_pulse_response(t, pulse_ticks)

    def draw(axes: list) -> None:
        for ax, (axis, (_, disturbance, size, scale, unit)) in zip(axes, FIG_5_PULSES.items()):
            ax.plot(t, responses[axis, "digital"] * scale, ":", label="digital (the paper's 1 kHz, 0.43 ms delay)")
            ax.plot(t, responses[axis, "analog"] * scale, "-.", label="analog")
            ax.plot(t, design * responses[axis, "analog"][pulse_ticks - 1] * scale, "-", color="0.6", lw=0.8,
                    label=f"paper's design: {DESIGN_OMEGA_RAD_S:g} rad/s, {DESIGN_ZETA:g} (2nd order, scaled to the analog's held value)")
            ax.set_ylabel(f"{axis} [{unit}]")
            ax.set_title(f"{disturbance} pulse of {size:g} {'N m' if disturbance.startswith('torque') else 'N'}, {FIG_5_PULSE_S:g} s",
                         fontsize=8)
        axes[0].legend(fontsize=7)
        axes[-1].set_xlabel("time [s]")

    figure = save_figure(out, "lamstf-fig5", draw, {"t_s": t, **{f"{a}_{m}": r for (a, m), r in responses.items()}}, panels=len(FIG_5_PULSES))
    faster = {axis: shapes[axis, "analog"][0] <= shapes[axis, "digital"][0] and shapes[axis, "analog"][1] > shapes[axis, "digital"][1]
              for axis in FIG_5_PULSES}
    per_axis = "; ".join(f"{a}: rise {shapes[a, 'analog'][0]} vs {shapes[a, 'digital'][0]} ms, overshoot {shapes[a, 'analog'][1]:.1%} vs "
                         f"{shapes[a, 'digital'][1]:.1%}" for a in FIG_5_PULSES)
    return Item("lamstf", "fig-5", "Fig. 5: digital vs analog pulse response, all five axes",
                FIG_5_CLAIM + " in each case", f"analog vs digital: {per_axis}",
                f"as described on {sum(faster.values())} of {len(faster)} axes", "qualitative",
                REPRODUCES if all(faster.values()) else DIFFERS,
                "" if all(faster.values()) else f"not so on {', '.join(a for a, ok in faster.items() if not ok)}", figure=figure)


def lamstf_items(out: Path, quick: bool) -> list[Item]:
    """The paper's items in report order: Tables A2, 1, 4, 3, 2, then Fig. 5 (``quick`` changes nothing here)."""
    from twin import Simulator, make_rig
    from twin.analysis import linearize

    rig = make_rig("lamstf")
    lin = linearize(rig, Simulator(rig, settings={"mode": "analog"}).settings)
    return [_table_a2(), _table_1(lin.open_loop_poles), _table_4(lin.closed_loop_poles), _table_3(), _table_2(out), _fig_5(out)]
