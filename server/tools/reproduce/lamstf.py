"""The LAMSTF paper, reproduced: its items for ``maglev-twin reproduce``."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from server.tools.reproduce.items import DIFFERS, NOT_REPRODUCIBLE, REPRODUCES, Item, save_figure, verdict_of


def lamstf_items(out: Path, quick: bool) -> list[Item]:
    from twin import Simulator, make_rig
    from twin.analysis import linearize
    from twin.commands import command_from_dict
    from twin.rigs.lamstf import frequency_damping
    from twin.rigs.lamstf.model import LamstfParams, bias_currents, fields_at

    items = []
    a2 = {"x": -8.1863e-03, "xz": 9.6504e-02, "xxx": 4.9139e-01, "xzx": -2.4689e-04, "xyy": 9.4051e-01, "xzz": -8.9865e-03}
    fields = fields_at(bias_currents(LamstfParams()))
    checks = [(fields[k], v, 1e-3) for k, v in a2.items()]
    items.append(Item("lamstf", "table-a2", "Table A2: bias fields and gradients", ", ".join(f"B_{k} {v:.5g}" for k, v in a2.items()),
                      ", ".join(f"{fields[k]:.5g}" for k in a2), f"largest {max(abs(t / p - 1) for t, p, _ in checks):.2%}", "0.1 %",
                      verdict_of(checks), "standard gravity: Table A2 fits g = 9.8137", checks=checks))
    rig = make_rig("lamstf")
    lin = linearize(rig, Simulator(rig, settings={"mode": "analog"}).settings)
    table1 = [58.7793, 57.8061, 9.7764, 7.9697, 0.9556]
    magnitudes = sorted({round(abs(p), 4) for p in lin.open_loop_poles}, reverse=True)
    checks = [(min(magnitudes, key=lambda m: abs(m - v)), v, 1e-3) for v in table1]
    items.append(Item("lamstf", "table-1", "Table 1: open-loop eigenvalues (magnitudes, 1/s)", ", ".join(f"{v:g}" for v in table1),
                      ", ".join(f"{t:.4f}" for t, _, _ in checks), f"largest {max(abs(t / p - 1) for t, p, _ in checks):.3%}",
                      "0.1 %", verdict_of(checks), checks=checks))
    table4 = [(85.39, 0.648), (76.91, 0.730), (81.48, 0.703), (81.09, 0.669), (81.50, 0.703), (635.2, 1.0), (641.4, 1.0)]
    got = frequency_damping(lin.closed_loop_poles)
    checks = []
    for f, z in table4:
        near = min(got, key=lambda fz: abs(fz[0] - f) / f + abs(fz[1] - z))
        checks += [(near[0], f, 5e-3), (near[1], z, 5e-3)]
    items.append(Item("lamstf", "table-4", "Table 4: closed-loop poles, 75 rad/s, 0.707, roll-off 750 rad/s (frequency/damping)",
                      ", ".join(f"{f}/{z}" for f, z in table4), ", ".join(f"{f:.2f}/{z:.3f}" for f, z in got),
                      f"largest {max(abs(t / p - 1) for t, p, _ in checks):.2%}", "0.5 %", verdict_of(checks), checks=checks))
    from twin.rigs.lamstf import AXES
    from twin.rigs.lamstf.model import closed_loop_matrix, design_gains

    p_gain, r_gain = design_gains(LamstfParams(), 75.0, 0.707)
    items.append(Item("lamstf", "table-3", "Table 3: position and rate gains of the example design (75 rad/s, 0.707)",
                      "the table's values are not in the text",
                      "; ".join(f"{a}: P {p:.4g}, R {r:.4g}" for a, p, r in zip(AXES, p_gain, r_gain)) + " (N/m and N s/m; N m/rad and N m s/rad for the angles)",
                      "-", "-", NOT_REPRODUCIBLE, "the twin's gains from eqs. (30)-(34); Table 4's poles, which follow from them, reproduce"))
    table2 = [(10.0, 0.707, 19.402, 22.117), (30.0, 0.707, 34.299, 24.971), (75.0, 0.707, 76.820, 73.133), (100.0, 0.707, 101.372, 98.608),
              (150.0, 0.707, 150.918, 149.075), (75.0, 0.1, 76.820, 73.133), (75.0, 0.5, 76.820, 73.133), (75.0, 0.9, 76.820, 73.133)]
    twin_pairs = []
    for omega, zeta, _, _ in table2:  # the coupled pitch/x pairs: the ones the design does not place exactly
        fz = frequency_damping(np.linalg.eigvals(closed_loop_matrix(LamstfParams(), *design_gains(LamstfParams(), omega, zeta), roll_off_rad_s=None)))
        coupled = sorted((f for f, z in fz if abs(f - omega) > 1e-6 * omega or abs(z - zeta) > 1e-6), reverse=True)
        twin_pairs.append(coupled[:2] if len(coupled) >= 2 else coupled + [omega])
    with open(out / "lamstf-table2.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["omega_rad_s", "zeta", "paper_1", "paper_2", "twin_1", "twin_2"])
        for (omega, zeta, p1, p2), pair in zip(table2, twin_pairs):
            writer.writerow([omega, zeta, p1, p2, *pair])
    at75 = twin_pairs[2]
    items.append(Item("lamstf", "table-2", "Table 2: coupled pitch/x poles (frequencies, rad/s)",
                      "; ".join(f"{o:g}/{z:g}: {a}, {b}" for o, z, a, b in table2[:5]),
                      "; ".join(f"{o:g}/{z:g}: {p[0]:.3f}, {p[1]:.3f}" for (o, z, _, _), p in zip(table2[:5], twin_pairs[:5])),
                      f"at 75 rad/s {at75[0] / 76.82 - 1:+.1%}, {at75[1] / 73.133 - 1:+.1%}", "0.5 %", DIFFERS,
                      "eq. (27) with the paper's own K B_xz = v M B_xz gives these; the printed values follow with v M left out of "
                      "the coupling term (tests/test_lamstf_model.py). The trend holds: coupling matters below 75 rad/s. All rows: "
                      "lamstf-table2.csv"))
    responses = {}
    for mode in ("digital", "analog"):
        sim = Simulator(make_rig("lamstf"), settings={"mode": mode, "params.sensor_noise": False})
        sim._state = sim.rig.steady_state(sim.rig.operating_point(sim.settings), sim.settings)
        sim.run_for(0.1)
        sim.submit(command_from_dict({"disturbance": {"force/z": 0.02, "duration_s": 0.3}}))
        block = sim.run_for(0.6)
        responses[mode] = block.column("position/z")
    t = np.arange(len(responses["digital"])) * 1e-3
    shapes = {}
    for mode, z in responses.items():
        held = z[299]
        shapes[mode] = (int(np.argmax(np.abs(z[:300]) >= 0.9 * abs(held))), float(np.max(np.abs(z[:300])) / abs(held) - 1))
    figure = save_figure(out, "lamstf-fig5", lambda ax: (
        ax.plot(t, responses["digital"] * 1e6, ":", label="digital (1 kHz, 0.43 ms)"), ax.plot(t, responses["analog"] * 1e6, "-.", label="analog"),
        ax.set_xlabel("time [s]"), ax.set_ylabel("z [um]"), ax.set_title("LAMSTF: response to a 20 mN, 0.3 s force pulse in z"), ax.legend()),
        {"t_s": t, "z_digital_m": responses["digital"], "z_analog_m": responses["analog"]})
    faster = shapes["analog"][0] < shapes["digital"][0] and shapes["analog"][1] > shapes["digital"][1]
    items.append(Item("lamstf", "fig-5", "Fig. 5: digital vs analog pulse response",
                      "the analog simulation predicts a faster rise time and more overshoot", f"rise {shapes['analog'][0]} vs {shapes['digital'][0]} ms, "
                      f"overshoot {shapes['analog'][1]:.1%} vs {shapes['digital'][1]:.1%}", "as described" if faster else "not as described",
                      "qualitative", REPRODUCES if faster else DIFFERS, figure=figure))
    return items
