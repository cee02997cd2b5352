"""The indirect-suspension (balls) paper, reproduced: its items for ``maglev-twin reproduce``."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from server.tools.reproduce.items import CALIBRATED, CONSISTENCY, DIFFERS, REPRODUCES, Item, save_figure, verdict_of
from server.tools.reproduce.jobs import Task, sweep
from twin.rigs.balls import paper
from twin.rigs.balls.paper import FIG3_SETTLE_S, FIG3_Z1_M, SENSOR_ERROR_M, SINGLE_I0_A


def _balls_fig3(out: Path, quick: bool) -> list[Item]:
    """Fig. 3: the PM released near the EM settles at 17.61 mm."""
    from twin import Simulator, make_rig

    sim = Simulator(make_rig("balls"), settings={"mode": "single"})
    block = sim.run_for(0.5)
    t, z = block.t_s, block.column("position/z1")
    settled = bool(np.all(np.abs(z[t >= FIG3_SETTLE_S] - FIG3_Z1_M) < SENSOR_ERROR_M))
    mm, um = f"{FIG3_Z1_M * 1e3:.2f} mm", f"{SENSOR_ERROR_M * 1e6:.0f} um"
    figure = save_figure(out, "balls-fig3", lambda ax: (
        ax.plot(t, z * 1e3, label="twin: z1"), ax.axhline(FIG3_Z1_M * 1e3, color="k", ls="--", label=f"paper: settles at {mm}"),
        ax.axvline(FIG3_SETTLE_S, color="k", ls=":", label=f"paper: within ~{FIG3_SETTLE_S:g} s"), ax.set_xlabel("time [s]"),
        ax.set_ylabel("z1 [mm]"), ax.set_title(f"Balls: the PM released near the EM settles at {mm} (Fig. 3)"), ax.legend(fontsize=8)),
        {"t_s": t, "z1_m": z})
    return [Item("balls", "fig-3", "Fig. 3: release and settling", f"settles at {mm} within ~{FIG3_SETTLE_S:g} s",
                 f"within +-{um} of {mm} from {FIG3_SETTLE_S:g} s: {settled}", "-", f"+-{um} (the sensor's detection error)",
                 REPRODUCES if settled else DIFFERS, "the PM's mass was derived from this equilibrium (17.61 mm at 0.30 A): "
                 "the rest point is calibrated; the settling within 0.1 s is the check", figure=figure, kind=CALIBRATED)]


def _balls_table2_alpha(out: Path, quick: bool) -> list[Item]:
    """Table 2 row alpha: the equilibrium holding the target."""
    from twin.rigs.balls import BallsParams, indirect_equilibrium

    alpha = paper.ROWS["alpha"]
    z1, current = indirect_equilibrium(BallsParams(), alpha.z20_m)
    checks = [(z1, alpha.z10_m, 1e-3), (current, alpha.i0_a, 1e-3)]
    return [Item("balls", "table-2-alpha", f"Table 2 row alpha: the equilibrium holding the target at {alpha.z20_m * 1e3:.2f} mm",
                 f"z1 = {alpha.z10_m * 1e3:.2f} mm, I0 = {alpha.i0_a:.2f} A", f"z1 = {z1 * 1e3:.3f} mm, I0 = {current:.4f} A",
                 f"{z1 / alpha.z10_m - 1:+.2%}, {current / alpha.i0_a - 1:+.2%}",
                 "0.1 %", verdict_of(checks), "the target's mass was derived from row alpha's target row: only the PM's row "
                 "(the other equation) is a check, and it balances to 0.06 % of the PM's weight", checks=checks, kind=CALIBRATED)]


def _balls_indirect_items(out: Path, quick: bool) -> list[Item]:
    return _balls_indirect(out)


# Table 2 (I0 in A, Z~10 and Z~20 in m) and Table 3 (K1 A/m, K2 1, K3 s, K4 A s/m), per row.
BALLS_ROWS = paper.ROWS


def _balls_row_settings(row: str) -> dict[str, Any]:
    """A row's settings; beta and gamma's references are not equilibria: set, not derived."""
    i0, z10, z20, k1, k2, k3, k4 = BALLS_ROWS[row]
    free = {"gains.free_references": True, "setpoint.z1": z10, "gains.i0": i0} if row != "alpha" else {}
    return {"mode": "indirect", "setpoint.z2": z20, "gains.k1": k1, "gains.k2": k2, "gains.k3": k3, "gains.k4": k4,
            "params.sensor_noise": False, **free}


def _balls_fig7(out: Path, quick: bool) -> list[Item]:
    """Fig. 7 (reference 18.1 mm): where eq. (3) has no root and where a simulation started next
    to its stable root fails; and Figs. 5-7 as one map over (K1, reference) from a sweep of
    releases at 17 mm, against what eq. (3) predicts for such a release."""
    from twin.rigs.balls import BallsParams, single_equilibria
    from twin.sweep import SweepSpec

    p = BallsParams()

    def roots(reference: float, k1: float) -> tuple[float, float]:
        try:
            return single_equilibria(p, reference, k1, SINGLE_I0_A)
        except ValueError:
            return math.nan, math.nan

    k1 = np.linspace(20.0, 150.0, 27 if quick else 131)
    stable, unstable = np.array([roots(paper.FIG7_REFERENCE_M, float(k)) for k in k1]).T
    # Each run starts 0.3 mm nearer the EM than the stable root, at the reference where there is
    # none, and no nearer than the release's 6 mm limit (params.initial_z1_m).
    points = [{"gains.k1": float(k), "params.initial_z1_m": max(float(s) - 0.3e-3, 6e-3) if math.isfinite(s) else paper.FIG7_REFERENCE_M}
              for k, s in zip(k1, stable)]
    spec = SweepSpec.from_dict({"rig": "balls", "duration_s": 3.0,
                                "settings": {"mode": "single", "setpoint.z1": paper.FIG7_REFERENCE_M, "params.sensor_noise": False},
                                "points": points})
    rows = sweep(spec)
    held = np.array([r["settled"] for r in rows])
    simulated = np.where(held, [r["steady_error/z1"] + paper.FIG7_REFERENCE_M for r in rows], math.nan)
    no_root = k1[~np.isfinite(stable)]
    failed = k1[(~held) & (k1 > 30)]  # below 30 A/m the stable root lies inside the EM (z1 < r1): pinned
    step = k1[1] - k1[0]

    curve = np.linspace(k1[0], k1[-1], EQ3_CURVE_POINTS)  # eq. (3) is cheap: a curve, however few runs
    curve_roots = np.array([roots(paper.FIG7_REFERENCE_M, float(k)) for k in curve])

    def draw(ax: Any) -> None:
        ax.plot(curve, curve_roots[:, 0] * 1e3, "-", color="C0", label="Z10^s, eq. (3)")
        ax.plot(curve, curve_roots[:, 1] * 1e3, ":", color="C0", label="Z10^u, eq. (3)")
        ax.plot(k1, simulated * 1e3, "x", color="C1", label="simulation (sweep), held")
        ax.axvspan(*paper.FIG7_NO_SUSPENSION_K1_A_M, color="C3", alpha=0.12, label="paper: not suspended, 31 < K1 < 67 A/m (experiment)")
        ax.set_xlabel("K1 [A/m]")
        ax.set_ylabel("Z10 [mm]")
        ax.set_ylim(0, 40)
        ax.set_title("Balls: equilibria against K1 at the reference 18.1 mm (Fig. 7)")
        ax.legend(fontsize=8)

    figure = save_figure(out, "balls-fig7", draw, {"k1_a_m": k1, "stable_z1_m": stable, "unstable_z1_m": unstable, "simulated_z1_m": simulated,
                                               "held": held.astype(float)})
    agree = len(failed) and abs(failed.min() - no_root.min()) <= step and abs(failed.max() - no_root.max()) <= step
    items = [Item("balls", "fig-7", "Fig. 7: no suspension at 18.1 mm", "31 < K1 < 67 A/m (experiment)",
                  f"eq. (3): no root for {no_root.min():.1f} <= K1 <= {no_root.max():.1f} A/m; simulation: not held for "
                  f"{failed.min():.1f} <= K1 <= {failed.max():.1f} A/m (grid {step:.1f} A/m)", "a narrower band", "-", DIFFERS,
                  "the paper's band is its measurement; eq. (3) with its own charges has no root only inside it, and the twin's "
                  f"simulation {'agrees with eq. (3) to the grid step' if agree else 'does not agree with eq. (3)'}", figure=figure)]
    items.append(_balls_map(out, quick, roots))
    return items


def _balls_map(out: Path, quick: bool, roots: Callable[[float, float], tuple[float, float]]) -> Item:
    """Figs. 5-7 as one map over the ranges where the paper says eq. (3) holds (30..150 A/m,
    16..19 mm): per point a run started between eq. (3)'s two roots, 0.3 mm from the stable one
    (at the reference where there is no root); held or not, and where held, at what position."""
    from twin.sweep import SweepSpec

    n_k1, n_ref = (25, 13) if quick else (121, 61)
    k1_axis, reference_axis = np.linspace(*paper.EQ3_K1_RANGE_A_M, n_k1), np.linspace(*paper.EQ3_REFERENCE_RANGE_M, n_ref)
    k1, reference = (v.ravel() for v in np.meshgrid(k1_axis, reference_axis, indexing="ij"))
    stable, unstable = np.array([roots(float(z), float(k)) for k, z in zip(k1, reference)]).T
    start = np.where(np.isfinite(stable), stable + np.minimum(0.3e-3, (unstable - stable) / 2), reference)
    points = [{"gains.k1": float(k), "setpoint.z1": float(z), "params.initial_z1_m": float(z0)} for k, z, z0 in zip(k1, reference, start)]
    spec = SweepSpec.from_dict({"rig": "balls", "duration_s": 2.0, "settings": {"mode": "single", "params.sensor_noise": False},
                                "points": points, "analyze": True})
    rows = sweep(spec)
    held = np.array([r["settled"] for r in rows])
    simulated = np.array([r["steady_error/z1"] for r in rows]) + reference
    root = np.isfinite(stable)
    # Z^s is the statically stable root; whether the 1 kHz loop holds it is the analysis's answer:
    # at a root needing only milliamperes the force per ampere is large and the sampled loop with
    # its velocity filter goes unstable, though the continuous loop the paper analyses is not.
    slowest = np.array([r.get("max_re_sampled_pole", math.nan) for r in rows])  # 1/s, continuous equivalent
    digital = slowest < 0
    continuous = np.array([r.get("max_re_pole", math.nan) < 0 for r in rows])
    # Held within 10 um in the run: the linearized loop decays a 0.3 mm start to 10 um in
    # ln(30)/|Re s| seconds, so next to the fold (Re s -> 0) a 2 s run cannot settle.
    in_time = -slowest * 2.0 >= math.log(0.3e-3 / 10e-6)
    predicted = root & digital & in_time
    close = held & root & (np.abs(simulated - stable) < 10e-6)
    # Every disagreement must lie on the predicted region's edge: within 2 grid steps of a point
    # predicted otherwise (the grid resolves the edge no better).
    from scipy.ndimage import maximum_filter, minimum_filter

    shape = (n_k1, n_ref)
    p_grid = predicted.reshape(shape).astype(int)
    edge = (maximum_filter(p_grid, size=5, mode="nearest") != minimum_filter(p_grid, size=5, mode="nearest")).ravel()
    disagree = close != predicted
    off_edge = int(np.sum(disagree & ~edge))
    grid = np.where(held, simulated - stable, np.nan).reshape(n_k1, n_ref)

    def draw(ax: Any) -> None:
        mesh = ax.pcolormesh(reference_axis * 1e3, k1_axis, grid * 1e6, shading="nearest", cmap="coolwarm", vmin=-10, vmax=10)
        ax.figure.colorbar(mesh, ax=ax, label="held: simulated - eq. (3) [um]; white: not held")
        ax.contour(reference_axis * 1e3, k1_axis, root.reshape(n_k1, n_ref).astype(float), levels=[0.5], colors="k")
        ax.contour(reference_axis * 1e3, k1_axis, digital.reshape(n_k1, n_ref).astype(float), levels=[0.5], colors="m", linestyles="--")
        ax.plot([paper.FIG7_REFERENCE_M * 1e3] * 2, paper.FIG7_NO_SUSPENSION_K1_A_M, color="k", lw=4, solid_capstyle="butt",
                label="paper: not suspended at 18.1 mm (Fig. 7)")
        ax.axhline(paper.FIG5_K1_A_M, color="k", ls=":", lw=0.8, label=f"paper: Fig. 5's K1 = {paper.FIG5_K1_A_M:g} A/m")
        ax.axvline(paper.FIG6_REFERENCE_M * 1e3, color="k", ls="-.", lw=0.8, label=f"paper: Fig. 6's reference {paper.FIG6_REFERENCE_M * 1e3:g} mm")
        ax.set_xlabel("reference Z~10 [mm]")
        ax.set_ylabel("K1 [A/m]")
        ax.set_title("Balls: Figs. 5-7 as one map; black: eq. (3)'s fold; magenta: 1 kHz loop's edge", fontsize=9)
        ax.legend(fontsize=7, loc="lower left")

    figure = save_figure(out, "balls-fig5-7-map", draw, {"k1_a_m": k1, "reference_m": reference, "eq3_stable_z1_m": stable,
                                                      "sampled_loop_stable": digital.astype(float), "held": held.astype(float),
                                                      "simulated_z1_m": simulated})
    lost = int(np.sum(root & ~digital))
    checks = [(float(off_edge), 0.0, 0.0)]
    return Item("balls", "fig-5-7-map", "Figs. 5-7 as one map over K1 30..150 A/m and the reference 16..19 mm",
                "eq. (3) gives the equilibrium over these ranges (Sec. III-C, III-D)",
                f"{n_k1} x {n_ref} runs: held within 10 um of eq. (3)'s stable root at {int(np.sum(close))} of {len(rows)} points; the analysis predicts "
                f"{int(np.sum(predicted))}: a root, a stable 1 kHz loop, and a decay fast enough for the 2 s run. They disagree at "
                f"{int(np.sum(disagree))} points, {off_edge} of them off the predicted region's edge. At {lost} points with a root the "
                f"sampled loop is unstable ({int(np.sum(root & ~digital & continuous))} of them stable as the continuous loop the paper analyses)",
                f"{off_edge} points off the edge", "every disagreement within 2 grid steps of the predicted edge", verdict_of(checks),
                "at a root that needs only milliamperes the force per ampere is large, and the sampled loop with its velocity filter "
                "is unstable there: eq. (3)'s statics do not see it", figure=figure, checks=checks, kind=CONSISTENCY)


def _balls_indirect(out: Path) -> list[Item]:
    """Figs. 8-9 (row alpha, the paper's simulation), Table 2-3 row beta (its experiment) and
    Figs. 13-14 (row gamma, the simulation it fitted to the experiment)."""
    return [*_balls_alpha(out), _balls_beta(), _balls_beta_charges(), *_balls_gamma(out)]


def _balls_alpha(out: Path) -> list[Item]:
    """Figs. 8-9: row alpha, the paper's simulation of indirect suspension."""
    from twin import Simulator, make_rig

    items = []
    sim = Simulator(make_rig("balls"), settings=_balls_row_settings("alpha"))
    block = sim.run_for(3.0)
    t, z1, z2, current = block.t_s, block.column("position/z1"), block.column("position/z2"), block.column("current/coil")
    lift = int(np.flatnonzero(z2 < z2[0] - 1e-6)[0])
    z10, i0 = sim.settings.setpoint["z1"], sim.settings.gain["i0"]
    z20, paper_z10, paper_i0 = BALLS_ROWS["alpha"].z20_m, BALLS_ROWS["alpha"].z10_m, BALLS_ROWS["alpha"].i0_a
    shown = t <= 1.0
    fig8 = save_figure(out, "balls-fig8", lambda ax: (ax.plot(t[shown], z1[shown] * 1e3, label="PM z1"), ax.plot(t[shown], z2[shown] * 1e3, label="target z2"),
                   ax.axvline(t[lift], color="k", ls=":", label="target leaves its stand"),
                   ax.axhline(paper_z10 * 1e3, color="C0", ls="--", lw=0.8, label=f"paper: reference Z~10 = {paper_z10 * 1e3:.2f} mm (Table 2 alpha)"),
                   ax.axhline(z20 * 1e3, color="C1", ls="--", lw=0.8, label=f"paper: reference Z~20 = {z20 * 1e3:.2f} mm (Table 2 alpha)"),
                   ax.set_xlabel("time [s]"), ax.set_ylabel("position [mm]"),
                   ax.set_title("Balls: indirect suspension, row alpha (Fig. 8, the simulation)"), ax.legend(fontsize=8)),
                   {"t_s": t, "z1_m": z1, "z2_m": z2})
    fig9 = save_figure(out, "balls-fig9", lambda ax: (ax.plot(t[shown], current[shown], label="twin: I"),
                   ax.axhline(paper_i0, color="k", ls="--", label=f"paper: I0 = {paper_i0:.2f} A (Table 2 alpha)"), ax.set_xlabel("time [s]"),
                   ax.set_ylabel("control output I [A]"), ax.set_title("Balls: control output, row alpha (Fig. 9)"), ax.legend(fontsize=8)),
                   {"t_s": t, "current_a": current})
    approach = float(np.max(z1[:lift]) - z1[0])
    checks = [(z1[-1], z10, 1e-4), (z2[-1], z20, 1e-4)]
    items.append(Item("balls", "fig-8", "Fig. 8: the PM approaches the target first, then the target is levitated (row alpha)",
                      "the PM moves to the target, the target lifts, both end at their references",
                      f"the PM moves {approach * 1e3:.2f} mm toward the target before it lifts at {t[lift]:.3f} s; at 3 s z1 = {z1[-1] * 1e3:.4f} mm, "
                      f"z2 = {z2[-1] * 1e3:.4f} mm", f"{(z1[-1] - z10) * 1e6:+.2f} um, {(z2[-1] - z20) * 1e6:+.2f} um", "0.01 %",
                      verdict_of(checks) if approach > 0.5e-3 else DIFFERS, "row alpha's references are the model's equilibrium by "
                      "construction (the target's mass comes from it): that the run ends there checks the simulation, not the paper",
                      figure=fig8, checks=checks, kind=CONSISTENCY))
    checks = [(current[-1], i0, 1e-4)]
    items.append(Item("balls", "fig-9", "Fig. 9: the control output returns to I0 (row alpha)", f"I converges to I0 = {i0:.4f} A",
                      f"I = {current[-1]:.5f} A at 3 s, peak {current.max():.3f} A", f"{current[-1] - i0:+.2e} A", "0.01 %", verdict_of(checks),
                      "as Fig. 8: I0 is row alpha's equilibrium current by construction", figure=fig9, checks=checks, kind=CONSISTENCY))

    return items


def _rest_point(row: str, params: Any) -> np.ndarray:
    """(z1 m, z2 m, I A) where eqs. (4)-(6) come to rest with the row's references and gains, the
    plant built with ``params``' charges and masses (a ``BallsParams``)."""
    from twin import Simulator
    from twin.rigs.balls import CALIBRATED, BallsRig

    rig = BallsRig()
    built = {f"params.{name}": getattr(params, name) for name in CALIBRATED}
    point = rig.operating_point(Simulator(rig, settings={**_balls_row_settings(row), **built}).settings)
    return np.array([point.state[0], point.state[1], point.inputs[0]])


STAND_CLEARED_M = 0.05
"""The target's stand moved to 50 mm (the setting's maximum) for an analysis of a rest point
below the real stand's 36.89 mm: the model's equilibrium, whether or not the rig could reach it."""


def _rest_stability(row: str) -> float:
    """The largest real part (1/s) of the closed loop's poles at the row's rest point (eqs. 4-6
    linearized there with the row's gains, the 1 kHz loop as the twin runs it; the stand moved
    out of the way, ``STAND_CLEARED_M``): < 0, stable."""
    from twin import Simulator
    from twin.analysis import linearize
    from twin.rigs.balls import BallsRig

    rig = BallsRig()
    settings = {**_balls_row_settings(row), "params.target_stand_z_m": STAND_CLEARED_M}
    lin = linearize(rig, Simulator(rig, settings=settings).settings)
    return float(max(np.real(lin.closed_loop_poles)))


def _run_row(row: str) -> tuple[Any, Any]:
    """A row's simulator after 3 s from the stand, and its samples."""
    from twin import Simulator
    from twin.rigs.balls import BallsRig

    sim = Simulator(BallsRig(), settings=_balls_row_settings(row))
    return sim, sim.run_for(3.0)


def _balls_beta() -> Item:
    """Tables 2-3 row beta: the experiment's references and gains."""
    from twin.rigs.balls import INFO, BallsParams

    # Row beta: the experiment's references and gains. At t = 0.22 s the PM was at 16.50 mm, the
    # target at 35.40 mm, I = 0.337 A (Sec. IV-D).
    beta_sim, beta = _run_row("beta")
    beta_z1, beta_z2, beta_i = paper.BETA_AT_0_22_S
    rest = _rest_point("beta", BallsParams())
    largest = _rest_stability("beta")
    stand = next(p.default for p in INFO.params if p.name == "target_stand_z_m")
    below = f"below the stand at {stand * 1e3:.2f} mm, so the rig cannot reach it" if rest[1] >= stand else "above the stand"
    stability = (f"{below}; analysed with the stand out of the way it is stable (largest real part {largest:.1f} 1/s)" if largest < 0 else
                 f"{below}; analysed with the stand out of the way it is unstable (a pole at {largest:+.1f} 1/s): the model "
                 "cannot suspend the target with these references at all")
    return Item("balls", "table-2-3-beta", "Tables 2-3 row beta: the experiment's references and gains",
                      f"at 0.22 s: z1 = {beta_z1 * 1e3:.2f} mm, z2 = {beta_z2 * 1e3:.2f} mm, I = {beta_i:.3f} A (experiment)",
                      f"eqs. (4)-(6) rest at z1 = {rest[0] * 1e3:.2f} mm, z2 = {rest[1] * 1e3:.2f} mm, I = {rest[2]:.3f} A; simulated from the stand: "
                      f"{', '.join(beta_sim.alarms) or beta_sim.fault or 'held'} at 3 s; that rest point is {stability}",
                      f"{(rest[0] - beta_z1) * 1e3:+.2f} mm, {(rest[1] - beta_z2) * 1e3:+.2f} mm, {rest[2] - beta_i:+.3f} A", "-", DIFFERS,
                      "the paper's own reason (Sec. IV-E): beta are the experiment's references, not equilibria of the model with its "
                      "estimated p0, m4, m5; that is why the paper computes row gamma")


CHARGES = ("params.p0_wb_a", "params.m4_wb", "params.m5_wb")


def _balls_beta_charges() -> Item:
    """Row beta calibrated: the charges that make the experiment's measured point (16.50 mm,
    35.40 mm, 0.337 A at 0.22 s) a rest of the plant (eq. 4, both accelerations zero; the masses
    the paper's), by the twin's own plant. Two equations for three charges: the Jacobian's rank
    says which combination stays free; each charge held at the paper's value in turn gives the
    other two. Then what those charges predict: the closed loop's rest with row beta's references
    and gains (eq. 6), against the measured point it was calibrated to."""
    from scipy.optimize import least_squares

    from twin import Simulator
    from twin.fit import _combination, calibrated_params
    from twin.rigs.balls import BallsRig

    rig, specs = BallsRig(), calibrated_params("balls")
    z1, z2, current = paper.BETA_AT_0_22_S
    paper_values = np.array([specs[n].default for n in CHARGES])
    x, u = np.array([z1, z2, 0.0, 0.0]), np.array([current])

    def accelerations(values: np.ndarray) -> np.ndarray:
        settings = Simulator(rig, settings={**_balls_row_settings("beta"), **dict(zip(CHARGES, values))}).settings
        return rig.plant_rhs(x, u, settings)[2:] / 9.80665  # in g

    relative = np.column_stack([(accelerations(paper_values * (1 + 1e-6 * e)) - accelerations(paper_values)) / 1e-6 for e in np.eye(3)])
    _, sv, vt = np.linalg.svd(relative)
    free = _combination(CHARGES, vt[-1]) if len(sv) < 3 or sv[-1] < 1e-6 * sv[0] else ""
    solutions = {}
    for held in range(3):
        others = [i for i in range(3) if i != held]

        def residual(scales: np.ndarray, held: int = held, others: list[int] = others) -> np.ndarray:
            values = paper_values.copy()
            values[others] *= scales
            return accelerations(values)

        solved = least_squares(residual, np.ones(2), xtol=1e-14, ftol=1e-14, gtol=1e-14)
        values = paper_values.copy()
        values[others] *= solved.x
        solutions[CHARGES[held]] = values
    calibrated = solutions["params.p0_wb_a"]  # p0 from the measured flux distribution (Sec. III-B); m4, m5 estimated
    built = {**_balls_row_settings("beta"), **dict(zip(CHARGES, calibrated)), "params.target_stand_z_m": STAND_CLEARED_M}
    built_settings = Simulator(rig, settings=built).settings
    rest = rig.operating_point(built_settings)
    predicted = np.array([rest.state[0], rest.state[1], rest.inputs[0]])
    law = rig.current_law(x, built_settings)  # eq. (6) at the measured point, the bodies at rest: no charge enters it
    texts = "; ".join(f"{n.removeprefix('params.')} held: " + ", ".join(f"{m.removeprefix('params.')} = {v:.4g}" for m, v in zip(CHARGES, vals) if m != n)
                      for n, vals in solutions.items())
    return Item("balls", "table-2-3-beta-charges", "Row beta calibrated: the charges that make the experiment's measured point a rest",
                f"z1 = {z1 * 1e3:.2f} mm, z2 = {z2 * 1e3:.2f} mm, I = {current:.3f} A (the experiment at 0.22 s); the paper blames its "
                "estimated p0, m4, m5 (Sec. IV-E)",
                f"rank {int(np.sum(sv > 1e-6 * sv[0]))} of 3: {free or 'all three fixed'}. {texts}. With p0 as measured, "
                f"m4 {100 * (calibrated[1] / paper_values[1] - 1):+.1f} % and m5 {100 * (calibrated[2] / paper_values[2] - 1):+.1f} % of the "
                f"paper's; eq. (6) with row beta's references then rests at z1 = {predicted[0] * 1e3:.2f} mm, z2 = {predicted[1] * 1e3:.2f} mm, "
                f"I = {predicted[2]:.3f} A",
                f"{(predicted[0] - z1) * 1e3:+.2f} mm, {(predicted[1] - z2) * 1e3:+.2f} mm, {predicted[2] - current:+.3f} A (predicted rest "
                "minus the measured point)", "-", CALIBRATED,
                "the point fixes two of the three charges' combinations (two force balances), so one charge must come from elsewhere: "
                f"p0 from the flux measurement. The controller's law is not used to calibrate: eq. (6) with row beta's references and gains "
                f"gives {law:.3f} A at the measured point at rest, not the {current:.3f} A measured, and no charge enters it, so no charges "
                "make that point the twin's closed-loop rest. The paper's bodies oscillated +-0.5 mm and I +-0.1 A about it for t > 0.22 s "
                "(Sec. IV-D), and its simulation leaves out the y-axis motion it blames (Sec. IV-E)",
                kind=CALIBRATED,
                data={"p0_wb_a": calibrated[0], "m4_wb": calibrated[1], "m5_wb": calibrated[2], "law_at_point_a": law, "predicted_z1_m": predicted[0],
                      "predicted_z2_m": predicted[1], "predicted_current_a": predicted[2]})


def _balls_gamma(out: Path) -> list[Item]:
    """Tables 2-3 row gamma, Figs. 13-14: the simulation the paper fitted to its experiment."""

    from twin.rigs.balls import BallsParams

    items = []
    # Row gamma: computed to match the experiment. Sec. IV-E: the PM settles at z1^eps = -1.07 mm and the
    # target at z2^eps = -1.08 mm. The masses come from positions printed to two decimals of a mm
    # (17.61, 17.41 and 35.89 mm): their rounding is the tolerance. The currents (0.30 A, 0.40 A)
    # are settings the experimenters chose, not measurements: they carry no rounding.
    gamma_sim, gamma = _run_row("gamma")
    eps1, eps2, gamma_i = paper.GAMMA_Z1_EPS_M, paper.GAMMA_Z2_EPS_M, paper.GAMMA_CURRENT_A
    i0, z10, z20 = BALLS_ROWS["gamma"][:3]
    nominal = _rest_point("gamma", BallsParams())
    dz = paper.POSITION_ROUNDING_M
    alpha = BALLS_ROWS["alpha"]
    # A new BallsParams derives its masses from these positions (dataclasses.replace would keep them).
    corners = np.array([_rest_point("gamma", BallsParams(single_z10_m=FIG3_Z1_M + a * dz, alpha_z10_m=alpha.z10_m + b * dz,
                                                         alpha_z20_m=alpha.z20_m + c * dz))
                        for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)])
    spread = np.max(np.abs(corners - nominal), axis=0)
    t = gamma.t_s
    e1, e2, current = gamma.column("error/z1"), gamma.column("error/z2"), gamma.column("current/coil")
    fig13 = save_figure(out, "balls-fig13", lambda ax: (ax.plot(t, e1 * 1e3, label="PM z1^eps"), ax.plot(t, e2 * 1e3, label="target z2^eps"),
                    ax.axhline(eps1 * 1e3, color="C0", ls=":", label=f"paper: z1^eps = {eps1 * 1e3:.2f} mm"),
                    ax.axhline(eps2 * 1e3, color="C1", ls=":", label=f"paper: z2^eps = {eps2 * 1e3:.2f} mm"), ax.set_xlabel("time [s]"),
                    ax.set_ylabel("deflection from the reference [mm]"), ax.set_title("Balls: row gamma (Fig. 13; dotted: the paper's end values)"),
                    ax.legend(fontsize=8)), {"t_s": t, "z1_eps_m": e1, "z2_eps_m": e2})
    fig14 = save_figure(out, "balls-fig14", lambda ax: (ax.plot(t, current - i0, label="twin: I - I0"),
                    ax.axhline(gamma_i - i0, color="k", ls=":", label=f"paper: I = {gamma_i:.3f} A (the experiment's)"), ax.set_xlabel("time [s]"),
                    ax.set_ylabel("I - I0 [A]"), ax.set_title("Balls: row gamma's control output (Fig. 14)"), ax.legend(fontsize=8)),
                    {"t_s": t, "current_deflection_a": current - i0})
    end = np.array([z10 + e1[-1], z20 + e2[-1], current[-1]])
    checks = [(end[0] - z10, eps1, spread[0] / -eps1), (end[1] - z20, eps2, spread[1] / -eps2)]
    items.append(Item("balls", "fig-13", "Tables 2-3 row gamma, Fig. 13: where the bodies settle off their references",
                      f"z1^eps = {eps1 * 1e3:.2f} mm, z2^eps = {eps2 * 1e3:.2f} mm",
                      f"z1^eps = {e1[-1] * 1e3:.3f} mm, z2^eps = {e2[-1] * 1e3:.3f} mm (simulated 3 s; "
                      f"eqs. (4)-(6) at rest: {(nominal[0] - z10) * 1e3:.3f}, {(nominal[1] - z20) * 1e3:.3f} mm)",
                      f"{(e1[-1] - eps1) * 1e3:+.3f} mm, {(e2[-1] - eps2) * 1e3:+.3f} mm",
                      f"+-{spread[0] * 1e3:.2f} mm, +-{spread[1] * 1e3:.2f} mm: what rounding the printed positions the masses come from moves it",
                      verdict_of(checks), figure=fig13, checks=checks))
    checks = [(end[2], gamma_i, spread[2] / gamma_i)]
    items.append(Item("balls", "fig-14", "Tables 2-3 row gamma, Fig. 14: the control output near the experiment's",
                      f"gamma was computed so that I matches the experiment's {gamma_i:.3f} A", f"I = {end[2]:.4f} A at 3 s", f"{end[2] - gamma_i:+.4f} A",
                      f"+-{spread[2]:.3f} A (the masses' rounding)", verdict_of(checks), figure=fig14, checks=checks))
    return items


def _paper_marks(ax: Any, key: str) -> None:
    """The paper's values on Figs. 5-6: Fig. 3's rest point (K1 = 125 A/m, the reference itself)
    on Fig. 5; the K1 range the experiment suspended the PM over, and the knee, on Fig. 6."""
    if key == "fig-5":
        ax.plot(FIG3_Z1_M * 1e3, FIG3_Z1_M * 1e3, "k*", ms=10, label=f"paper: Fig. 3's rest point, {FIG3_Z1_M * 1e3:.2f} mm")
    else:
        ax.axvspan(*paper.FIG6_SUSPENDED_K1_A_M, color="C2", alpha=0.08, label="paper: suspended, 33..150 A/m (experiment)")
        ax.axvline(paper.FIG6_K1_KNEE_A_M, color="k", ls=":", label=f"paper: the knee, K1 = {paper.FIG6_K1_KNEE_A_M:g} A/m")


EQ3_CURVE_POINTS = 200
"""Points of eq. (3)'s curves in Figs. 5-6 (the simulations are the dots, fewer with --quick)."""


def _balls_equilibria(out: Path, quick: bool) -> list[Item]:
    """Figs. 5-6: the PM's equilibrium against the reference (K1 = 125 A/m) and against K1
    (reference 17.35 mm), from eq. (3) and from a sweep of simulations started near it."""
    from twin.rigs.balls import BallsParams, single_equilibria
    from twin.sweep import SweepSpec

    p, items = BallsParams(), []
    k1_fig5, ref_fig6, knee = paper.FIG5_K1_A_M, paper.FIG6_REFERENCE_M, paper.FIG6_K1_KNEE_A_M
    # (key, title, swept setting, values, eq. (3)'s root, fixed settings, axis scale and label, start offset from the
    # root (m), run length (s)): near the band's edge (K1 -> 33 A/m) the PM settles slowly, hence 3 s there.
    cases = (
        ("fig-5", "Fig. 5: equilibrium against the reference (K1 = 125 A/m)", "setpoint.z1", np.linspace(16e-3, 19e-3, 7 if quick else 25),
         lambda v: single_equilibria(p, v, k1_fig5, SINGLE_I0_A), {"gains.k1": k1_fig5}, 1e3, "reference Z~10 [mm]", -0.3e-3, 2.0),
        ("fig-6", "Fig. 6: equilibrium against K1 (reference 17.35 mm)", "gains.k1",
         np.array([33.0, 40.0, 60.0, 80.0, 100.0, 125.0, 150.0]) if quick else np.linspace(*paper.FIG6_SUSPENDED_K1_A_M, 40),
         lambda v: single_equilibria(p, ref_fig6, v, SINGLE_I0_A), {"setpoint.z1": ref_fig6}, 1.0, "K1 [A/m]", 0.3e-3, 3.0),
    )
    for key, title, name, values, eq3, fixed, scale, label, start, duration in cases:
        roots = np.array([eq3(float(v))[0] for v in values])
        curve = np.linspace(values[0], values[-1], EQ3_CURVE_POINTS)  # eq. (3) is cheap: a curve, however few runs
        both = np.array([eq3(float(v)) for v in curve])
        points = [{name: float(v), **fixed, "params.initial_z1_m": float(r) + start} for v, r in zip(values, roots)]
        spec = SweepSpec.from_dict({"rig": "balls", "duration_s": duration, "settings": {"mode": "single", "params.sensor_noise": False}, "points": points})
        rows = sweep(spec)
        simulated = np.array([r["steady_error/z1"] + (r.get("setpoint.z1") or ref_fig6) for r in rows])
        worst = float(np.max(np.abs(simulated - roots)))
        figure = save_figure(out, f"balls-{key}", lambda ax, v=values, c=curve, b=both, sm=simulated, sc=scale, lb=label, k=key: (
            ax.plot(c * sc, b[:, 0] * 1e3, "-", label="eq. (3), stable root"), ax.plot(c * sc, b[:, 1] * 1e3, "--", label="eq. (3), unstable root"),
            ax.plot(v * sc, sm * 1e3, "o", label="simulation (sweep)"), _paper_marks(ax, k),
            ax.set_xlabel(lb), ax.set_ylabel("equilibrium z1 [mm]"), ax.legend(fontsize=8)),
            {name: curve, "eq3_stable_z1_m": both[:, 0], "eq3_unstable_z1_m": both[:, 1]})
        verdict = REPRODUCES if worst < 0.1e-6 else DIFFERS
        note = "the paper's measured points are not in the text: the twin's simulation against the paper's own eq. (3)"
        if key == "fig-6":  # "the change for K1 >= 60 A/m is much smaller than for K1 < 60 A/m"
            above = roots[values >= knee]
            below = roots[values <= knee]
            shape = (above.max() - above.min()) < 0.5 * (below.max() - below.min())
            verdict = verdict if shape else DIFFERS
            note += f"; the change above 60 A/m is {'much smaller' if shape else 'not smaller'} than below, as the paper says"
        items.append(Item("balls", key, title, "curves (not in the text)", f"simulation within {worst * 1e9:.1f} nm of eq. (3)", "-",
                          "0.1 um", verdict, note, figure=figure, kind=CONSISTENCY))
    return items


BALLS_TASKS = (Task(_balls_fig3), Task(_balls_equilibria), Task(_balls_table2_alpha), Task(_balls_fig7, in_parent=True),
               Task(_balls_indirect_items))
"""The paper's items in report order, in independent tasks; Figs. 5-7's sweeps run on the report's pool."""
