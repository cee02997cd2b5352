"""The Angstrom Stage paper, reproduced: its items for ``maglev-twin reproduce``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from server.tools.reproduce.items import DIFFERS, NOT_REPRODUCIBLE, Item, save_figure, verdict_of


def angstrom_items(out: Path, quick: bool) -> list[Item]:
    from twin import Simulator, make_rig
    from twin.rigs.angstrom import model

    items = []
    values = [(model.probe_damping_constant(), 6.2e-8, "b_c [N s m^2]"), (model.pad_damping_constant(), 9.1e-7, "b_a [N s m^2]"),
              (model.probe_damping_constant() / 1e-12, 6.2e4, "B_c at 100 um [N s/m]"), (model.pad_damping_constant() / 2.7e-11, 3.4e4, "B_a at 300 um [N s/m]")]
    checks = [(t, p, 1e-2) for t, p, _ in values]
    items.append(Item("angstrom", "dampers", "Eqs. (2)-(5): damping constants", ", ".join(f"{n} {p:.2g}" for _, p, n in values),
                      ", ".join(f"{t:.4g}" for t, _, _ in values), f"largest {max(abs(t / p - 1) for t, p, _ in checks):.2%}", "1 %",
                      verdict_of(checks), "the paper rounds to two digits", checks=checks))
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
    duration = 22.5
    sim = Simulator(make_rig("angstrom"), settings={"mode": "position", "setpoint.x": 25e-6})
    sim.run_for(3.0)
    sim.submit_settings({"mode": "velocity", "setpoint.v_x": -2e-6})
    block = sim.run_for(duration)
    t, x = block.t_s - block.t_s[0], block.column("position/x")
    slope, offset = np.polyfit(t, x, 1)
    deviation = x - (slope * t + offset)
    start, end = (model.damping_matrix(np.array([v, 0, 0, 0, 0, 0.0]))[0, 0] for v in (x[0], x[-1]))
    figure = save_figure(out, "angstrom-fig7-8", lambda ax: (ax.plot(t, deviation * 1e9), ax.set_xlabel("time [s]"),
                     ax.set_ylabel("deviation from the best-fit line [nm]"), ax.set_title("Angstrom Stage: -2 um/s scan, +25 to -20 um (Figs. 7-8)")),
                     {"t_s": t, "x_m": x, "deviation_m": deviation})
    checks = [(-slope, 2e-6, 1e-2)]
    items.append(Item("angstrom", "fig-7", "Fig. 7-8: constant-velocity scan", "-2 um/s; the error from the best-fit line < 20 nm",
                      f"{slope * 1e6:.4f} um/s; {np.abs(deviation).max() * 1e9:.1f} nm", f"{(-slope / 2e-6 - 1):+.2%}", "1 %, 20 nm",
                      verdict_of(checks) if np.abs(deviation).max() < 20e-9 else DIFFERS, figure=figure, checks=checks))
    items.append(_angstrom_fig9(out, 60.0 if quick else 300.0))
    checks = [(start, 135_300, 1e-2)]
    items.append(Item("angstrom", "fig-7-damping", "Fig. 7: b_xx at the scan's ends", "135,300 -> 369,200 N s/m", f"{start:,.0f} -> {end:,.0f} N s/m",
                      f"{start / 135_300 - 1:+.1%}, {end / 369_200 - 1:+.1%}", "1 %", DIFFERS,
                      "the start matches; the end does not follow from the nominal gaps with b_c and b_a: the paper says its gaps "
                      "differed from nominal (Fig. 8)", checks=checks))
    return items


def _angstrom_fig9(out: Path, record_s: float) -> Item:
    """Fig. 9: 0.5 nm steps at 5 Hz, and the noise through the paper's 1 Hz filter over a
    ``record_s`` record at rest."""
    from twin import Simulator, make_rig
    from twin.rigs.angstrom import through_1_hz as one_hz

    sim = Simulator(make_rig("angstrom"), seed=3, settings={"mode": "position"})
    sim.run_for(1.0)
    quiet = sim.run_for(record_s)
    sigma = float(one_hz(quiet.column("position/y"))[3 * 743:].std())
    blocks = []
    for k in range(1, 5):
        sim.submit_settings({"setpoint.x": 0.5e-9 * k})
        blocks.append(sim.run_for(2.0))
    t = np.concatenate([b.t_s for b in blocks]) - blocks[0].t_s[0]
    x = one_hz(np.concatenate([b.column("position/x") for b in blocks]))
    levels = [x[(k + 1) * len(blocks[0]) - 370:(k + 1) * len(blocks[0])].mean() for k in range(4)]
    steps = np.diff(levels)
    figure = save_figure(out, "angstrom-fig9", lambda ax: (ax.plot(t, x * 1e9), ax.set_xlabel("time [s]"), ax.set_ylabel("x through 1 Hz [nm]"),
                     ax.set_title("Angstrom Stage: 0.5 nm steps at 5 Hz bandwidth (Fig. 9)")), {"t_s": t, "x_1hz_m": x})
    checks = [(sigma, 0.05e-9, 0.25)] + [(float(s), 0.5e-9, 0.3) for s in steps]
    return Item("angstrom", "fig-9", "Fig. 9: 0.5 nm steps and the noise through 1 Hz", "0.5 nm steps; about 0.05 nm",
                f"steps {', '.join(f'{v * 1e9:.2f}' for v in steps)} nm; {sigma * 1e9:.3f} nm (y, one probe)", "-",
                "steps 30 %, noise 25 % ('about')", verdict_of(checks), "the probe noise (4.2 nm per sample) is derived from the paper's 0.05 nm",
                figure=figure, checks=checks)
