"""The Angstrom Stage's constant-velocity scan (Figs. 7-8) and b_xx at its ends, reproduced: the
scan three ways (the nominal model with the 12-bit DAC, without its quantization, with null-gap
errors), b_xx's readings of the scan's end, and null gaps fitted to the printed b_xx values."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from server.tools.reproduce.items import CALIBRATED, CONSISTENCY, DIFFERS, REPRODUCES, Item, save_figure, verdict_of

SETTLE_S = 3.0
"""Position control at the scan's start before the scan."""
SCAN_SPEED_TOLERANCE = 1e-2
"""Relative, on the scan's fitted speed: the open loop's accuracy (the paper gives no error)."""
SCAN_DAMPING_TOLERANCE = 1e-2
"""Relative, on b_xx at the scan's ends."""
FIT_TOLERANCE = 1e-6
"""Relative: how closely the fitted null gaps give back the b_xx values they were fitted to."""
SCAN_GAP_ERRORS = {"params.actuator_null_gap_error_m": 1e-6, "params.probe_null_gap_error_m": 0.5e-6}
"""Choice: the null-gap errors of the scan run beside the nominal one (1 um on the actuators' 300 um,
0.5 um on the probes' 100 um: machining tolerances; the paper names the cause, Fig. 8, not the sizes)."""
NO_DAC = {"params.dac_quantization": False}
"""The nominal scan with exact currents: what is left of its deviation is not the DAC's."""
X_PROBES, X_ACTUATORS = (13, 14), (2, 5)
"""Indices into the 18 elements (a1..a12, c1..c6): the probes c2, c3 on the -x face, and the
actuators a3 (+x face) and a6 (-x face), the only elements in b_xx (Appendix)."""
UM, NM = 1e6, 1e9
"""Display scales: um and nm per m."""


def _scan(settings: dict, rig=None) -> dict[str, np.ndarray]:
    """Figs. 7-8's open-loop scan under ``settings`` on ``rig`` (default: the Angstrom Stage):
    t (s from its start), x (m, the platen's) and the current of a6 (A)."""
    from twin import Simulator, make_rig
    from twin.rigs.angstrom import paper

    duration = round((paper.SCAN_START_M - paper.SCAN_END_M) / -paper.SCAN_VELOCITY_M_S, 6)  # s: 22.5
    start = {"mode": "position", "setpoint.x": paper.SCAN_START_M, **settings}
    sim = Simulator(rig or make_rig("angstrom"), settings=start)
    sim.run_for(SETTLE_S)
    sim.submit_settings({"mode": "velocity", "setpoint.v_x": paper.SCAN_VELOCITY_M_S})
    block = sim.run_for(duration)
    return {"t": block.t_s - block.t_s[0], "x": block.column("position/x"), "i_a6": block.column("current/a6")}


def _deviation(scan: dict[str, np.ndarray]) -> tuple[float, np.ndarray]:
    """(the fitted speed in m/s, the deviation from the best-fit line in m)."""
    slope, offset = np.polyfit(scan["t"], scan["x"], 1)
    return float(slope), scan["x"] - (slope * scan["t"] + offset)


def angstrom_fig7(out: Path) -> tuple[Item, tuple[float, float]]:
    """Figs. 7-8: the open-loop scan at -2 um/s from x = +25 to -20 um, its speed and its
    deviation from the best-fit line three ways, each labelled: the nominal model with the 12-bit
    DAC (exact otherwise: what is left is the DAC's quantization), the nominal model without the
    DAC's quantization (``params.dac_quantization`` off), and with null-gap errors (the paper's
    cause); also b_xx (N s/m) at the scan's two ends."""
    from twin.rigs.angstrom import paper

    runs = {"dac": _scan({}), "no_dac": _scan(NO_DAC), "gaps": _scan(SCAN_GAP_ERRORS)}
    fitted = {k: _deviation(v) for k, v in runs.items()}
    slope = fitted["dac"][0]
    worst = {k: float(np.abs(d).max()) for k, (_, d) in fitted.items()}
    errors = f"null gaps off by {SCAN_GAP_ERRORS['params.actuator_null_gap_error_m'] * UM:g} um (actuators), " \
             f"{SCAN_GAP_ERRORS['params.probe_null_gap_error_m'] * UM:g} um (probes)"
    labels = {"dac": "nominal model with the 12-bit DAC", "no_dac": "nominal model without the DAC's quantization", "gaps": errors}
    figure = _scan_figure(out, runs, fitted, labels)
    speed = -paper.SCAN_VELOCITY_M_S
    checks = [(-slope, speed, SCAN_SPEED_TOLERANCE)]
    within = worst["dac"] < paper.SCAN_MAX_ERROR_M
    item = Item("angstrom", "fig-7", "Fig. 7-8: constant-velocity scan",
                f"{paper.SCAN_VELOCITY_M_S * UM:g} um/s; the error from the best-fit line < {paper.SCAN_MAX_ERROR_M * NM:g} nm, "
                "a repeatable pattern from null gaps that differed from nominal",
                f"{slope * UM:.4f} um/s; from the best-fit line: {worst['dac'] * NM:.1f} nm with the {labels['dac']} "
                f"(its only error: the DAC's quantization); {worst['no_dac'] * NM:.2f} nm with the {labels['no_dac']}; "
                f"with {errors}: {worst['gaps'] * NM:.1f} nm in a smooth pattern",
                f"{(-slope / speed - 1):+.2%}", f"{SCAN_SPEED_TOLERANCE * 100:g} %, {paper.SCAN_MAX_ERROR_M * NM:g} nm",
                verdict_of(checks) if within else DIFFERS,
                "the nominal model's deviation is not the paper's mechanism: without the DAC's quantization it all but vanishes; "
                f"the gap errors are the paper's cause; those chosen here give more than {paper.SCAN_MAX_ERROR_M * NM:g} nm, so the "
                "paper's fitted gaps were closer than that", figure=figure, checks=checks,
                data={"speed_m_s": slope, "deviation_dac_m": worst["dac"], "deviation_no_dac_m": worst["no_dac"],
                      "deviation_gap_errors_m": worst["gaps"], "paper_max_deviation_m": paper.SCAN_MAX_ERROR_M,
                      "i_a6_end_a": float(runs["dac"]["i_a6"][-1])})
    x = runs["dac"]["x"]
    return item, (b_xx(x[0]), b_xx(x[-1]))


def _scan_figure(out: Path, runs: dict, fitted: dict, labels: dict) -> str:
    """Figs. 7-8 as the paper plots them: the scan itself with the paper's start, end and speed
    marked, and each run's deviation from its best-fit line against the paper's 20 nm."""
    from twin.rigs.angstrom import paper

    t_end = (paper.SCAN_START_M - paper.SCAN_END_M) / -paper.SCAN_VELOCITY_M_S
    styles = {"dac": "-", "no_dac": "-.", "gaps": "--"}

    def draw(axes) -> None:
        for key in ("dac", "gaps"):
            axes[0].plot(runs[key]["t"], runs[key]["x"] * UM, styles[key], label=labels[key])
        axes[0].plot([0, t_end], [paper.SCAN_START_M * UM, paper.SCAN_END_M * UM], "ko", ms=4,
                     label=f"the paper: {paper.SCAN_START_M * UM:+g} to {paper.SCAN_END_M * UM:g} um at {paper.SCAN_VELOCITY_M_S * UM:g} um/s")
        axes[0].set_xlabel("time from the scan's start [s]")
        axes[0].set_ylabel("x [um]")
        axes[0].set_title("Angstrom Stage: the open-loop scan (Fig. 7)", fontsize=9)
        axes[0].legend(fontsize=7)
        for key in ("dac", "no_dac", "gaps"):
            axes[1].plot(runs[key]["t"], fitted[key][1] * NM, styles[key], label=labels[key])
        for v in (-1, 1):
            axes[1].axhline(v * paper.SCAN_MAX_ERROR_M * NM, color="k", ls=":", lw=0.8,
                            label=f"the paper: < {paper.SCAN_MAX_ERROR_M * NM:g} nm" if v > 0 else None)
        axes[1].set_xlabel("time from the scan's start [s]")
        axes[1].set_ylabel("x from the best-fit line [nm]")
        axes[1].set_title("Fig. 8: the deviation from the best-fit line", fontsize=9)
        axes[1].legend(fontsize=7)

    columns = {"t_s": runs["dac"]["t"], "x_m": runs["dac"]["x"], "deviation_m": fitted["dac"][1],
               "x_no_dac_m": runs["no_dac"]["x"], "deviation_no_dac_m": fitted["no_dac"][1],
               "x_gap_errors_m": runs["gaps"]["x"], "deviation_gap_errors_m": fitted["gaps"][1]}
    return save_figure(out, "angstrom-fig7-8", draw, columns, panels=2)


def b_xx(x_m: float, null_gaps_m: np.ndarray | None = None) -> float:
    """b_xx (N s/m) with the platen at ``x_m`` along x (its true pose), the null gaps
    ``null_gaps_m`` (m; default every gap nominal, Appendix)."""
    from twin.rigs.angstrom import model

    return float(model.damping_matrix(np.array([x_m, 0, 0, 0, 0, 0.0]), null_gaps_m)[0, 0])


def fitted_null_gaps() -> dict[str, np.ndarray]:
    """Null-gap errors (18, m) fitted to the paper's b_xx: ``probes``, the x probes c2, c3 (one
    error for both) fitted to the end's 369,200 N s/m alone; ``both``, the x probes and the x
    actuators a3, a6 (one error each pair) fitted to both ends (135,300 and 369,200); ``a3`` and
    ``a6``, the same with only that actuator's gap free (the two numbers do not split them)."""
    from scipy.optimize import brentq, least_squares

    from twin.rigs.angstrom import model, paper

    nominal = model.nominal_gaps()

    def errors(probe_m: float, actuators_m: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
        out = np.zeros(len(nominal))
        out[list(X_PROBES)] = probe_m
        out[list(X_ACTUATORS)] = actuators_m
        return out

    ends = (paper.SCAN_START_M, paper.SCAN_DAMPING_START_N_S_M), (paper.SCAN_END_M, paper.SCAN_DAMPING_END_N_S_M)

    def fit(actuators) -> np.ndarray:  # solved in um: well scaled
        def residual(p: np.ndarray) -> list[float]:
            return [b_xx(x, nominal + errors(p[0] / UM, actuators(p[1] / UM))) / b - 1 for x, b in ends]

        p = least_squares(residual, [-5.0, 10.0], xtol=1e-14, ftol=1e-14, gtol=1e-14).x
        return errors(p[0] / UM, actuators(p[1] / UM))

    x_end, b_end = ends[1]
    probe = brentq(lambda e: b_xx(x_end, nominal + errors(e)) - b_end, -20e-6, 10e-6, xtol=1e-15)
    return {"probes": errors(probe), "both": fit(lambda a: (a, a)), "a3": fit(lambda a: (a, 0.0)), "a6": fit(lambda a: (0.0, a))}


def angstrom_fig7_damping(start: float, end: float) -> Item:
    """Fig. 7's text: b_xx (N s/m) at the scan's start and end, from the nominal gaps, and the
    readings of the end's value: the same model over a symmetric stroke, or other gaps (the
    fitted ones: ``angstrom_fitted_gaps``)."""
    from scipy.optimize import brentq

    from twin.rigs.angstrom import model, paper

    paper_start, paper_end = paper.SCAN_DAMPING_START_N_S_M, paper.SCAN_DAMPING_END_N_S_M
    symmetric_m = -paper.SCAN_START_M
    symmetric = b_xx(symmetric_m)
    reached_m = brentq(lambda x: b_xx(x) - paper_end, 2 * symmetric_m, paper.SCAN_END_M)
    fits = fitted_null_gaps()
    probe_m = fits["probes"][X_PROBES[0]]
    probe_start = b_xx(paper.SCAN_START_M, model.nominal_gaps() + fits["probes"])
    both = fits["both"]
    checks = [(start, paper_start, SCAN_DAMPING_TOLERANCE)]
    return Item("angstrom", "fig-7-damping", "Fig. 7: b_xx at the scan's ends", f"{paper_start:,.0f} -> {paper_end:,.0f} N s/m",
                f"nominal gaps: {start:,.0f} at {paper.SCAN_START_M * UM:+g} um -> {end:,.0f} at the printed end {paper.SCAN_END_M * UM:g} um; "
                f"over a symmetric stroke, at {symmetric_m * UM:g} um: {symmetric:,.0f} ({symmetric / paper_end - 1:+.1%}); "
                f"the printed {paper_end:,.0f} falls at {reached_m * UM:.2f} um; with fitted null gaps (calibrated, next item): "
                f"the x probes c2, c3 {probe_m * UM:+.2f} um alone give the end but {probe_start:,.0f} at the start "
                f"({probe_start / paper_start - 1:+.1%}); both ends need c2, c3 {both[X_PROBES[0]] * UM:+.2f} um and a3, a6 "
                f"{both[X_ACTUATORS[0]] * UM:+.2f} um",
                f"{start / paper_start - 1:+.1%}, {end / paper_end - 1:+.1%} at the printed end",
                f"{SCAN_DAMPING_TOLERANCE * 100:g} %", DIFFERS,
                "the start matches; the end does not follow from the nominal gaps at -20 um. Three readings: the end value is "
                f"the same model's at a symmetric +-{paper.SCAN_START_M * UM:g} um stroke (within {abs(symmetric / paper_end - 1):.1%}), or "
                "the gaps differed from nominal (the paper says they did, Fig. 8): null gaps fitted to the printed values "
                "(calibrated on them, so they prove nothing here; what else they change is the next item)", checks=checks,
                data={"b_xx_start_n_s_m": start, "b_xx_end_n_s_m": end, "b_xx_symmetric_n_s_m": symmetric, "symmetric_end_m": symmetric_m,
                      "printed_end_value_at_m": reached_m, "fitted_probe_alone_m": probe_m, "b_xx_start_probe_alone_n_s_m": probe_start,
                      "fitted_probes_m": both[X_PROBES[0]], "fitted_actuators_m": both[X_ACTUATORS[0]]})


def _rig_with_null_gaps(errors_m: np.ndarray):
    """The Angstrom Stage with its plant's null gaps off by ``errors_m`` (18, m) beyond what its
    params set (the controller's model keeps the nominal gaps, as with the params)."""
    from twin.rigs.angstrom import AngstromRig

    class FittedGaps(AngstromRig):
        def true_null_gaps(self, params) -> np.ndarray:
            return super().true_null_gaps(params) + errors_m

    return FittedGaps()


def angstrom_fitted_gaps(out: Path, nominal_i_a6_end_a: float | None = None) -> Item:
    """The gap-error reading of b_xx: the x probes' and x actuators' null gaps fitted to the
    paper's two b_xx values (calibrated: they give them back by construction), and what they
    predict elsewhere: the other diagonal entries, the nominal probes' x, a6's current, and
    the scan itself (its speed and its deviation from the best-fit line against the paper's).
    ``nominal_i_a6_end_a``: a6's current (A) at the nominal scan's end, if already run (``angstrom_fig7``)."""
    from twin.rigs.angstrom import model, paper

    fits = fitted_null_gaps()
    both = fits["both"]
    nominal = model.nominal_gaps()
    ends = ((paper.SCAN_START_M, paper.SCAN_DAMPING_START_N_S_M), (paper.SCAN_END_M, paper.SCAN_DAMPING_END_N_S_M))
    checks = [(b_xx(x, nominal + both), b, FIT_TOLERANCE) for x, b in ends]
    probe_m, actuator_m = both[X_PROBES[0]], both[X_ACTUATORS[0]]
    diag_nominal = np.diag(model.damping_matrix(np.zeros(6)))
    diag_fitted = np.diag(model.damping_matrix(np.zeros(6), nominal + both))
    change = diag_fitted / diag_nominal - 1
    names = ("b_xx", "b_yy", "b_zz", "b_thx_thx", "b_thy_thy", "b_thz_thz")
    changed = ", ".join(f"{n} {c:+.1%}" for n, c in zip(names, change) if abs(c) > 1e-12)
    unchanged = ", ".join(n for n, c in zip(names, change) if abs(c) <= 1e-12)
    # The scan from the true +25 um: the nominal probes read it probe_m lower (x_hat = x + the error).
    scan = _scan({"setpoint.x": paper.SCAN_START_M + probe_m}, _rig_with_null_gaps(both))
    i_nominal = _scan({})["i_a6"][-1] if nominal_i_a6_end_a is None else nominal_i_a6_end_a  # the same deterministic run
    slope, deviation = _deviation(scan)
    worst = float(np.abs(deviation).max())
    split = ", ".join(f"{k} alone: c2, c3 {fits[k][X_PROBES[0]] * UM:+.2f} um, {k} {fits[k][X_ACTUATORS[k == 'a6']] * UM:+.2f} um" for k in ("a3", "a6"))
    figure = save_figure(out, "angstrom-fig8-fitted", lambda ax: (
        ax.plot(scan["t"], deviation * NM, label=f"null gaps fitted to b_xx: c2, c3 {probe_m * UM:+.2f} um, a3, a6 {actuator_m * UM:+.2f} um"),
        [ax.axhline(v * paper.SCAN_MAX_ERROR_M * NM, color="k", ls=":", lw=0.8, label="the paper: < 20 nm" if v > 0 else None) for v in (-1, 1)],
        ax.set_xlabel("time from the scan's start [s]"), ax.set_ylabel("x from the best-fit line [nm]"),
        ax.set_title("Angstrom Stage: the scan with the null gaps fitted to b_xx (Fig. 8)", fontsize=9), ax.legend(fontsize=7)),
        {"t_s": scan["t"], "x_m": scan["x"], "deviation_m": deviation})
    data = {"fitted_probes_c2_c3_m": probe_m, "fitted_actuators_a3_a6_m": actuator_m, "fitted_probe_alone_m": fits["probes"][X_PROBES[0]],
            **{f"{n}_change": float(c) for n, c in zip(names, change)}, "scan_speed_m_s": slope, "scan_deviation_m": worst,
            "i_a6_end_a": scan["i_a6"][-1], "i_a6_end_nominal_a": i_nominal}
    return Item("angstrom", "fig-7-fitted-gaps", "Fig. 7: null gaps fitted to b_xx at the scan's ends (calibrated there)",
                f"{paper.SCAN_DAMPING_START_N_S_M:,.0f} -> {paper.SCAN_DAMPING_END_N_S_M:,.0f} N s/m",
                f"the x probes c2, c3 {probe_m * UM:+.2f} um and the x actuators a3, a6 {actuator_m * UM:+.2f} um from their 100 and 300 um "
                f"give both ({split}; the x probes alone, {fits['probes'][X_PROBES[0]] * UM:+.2f} um, give the end only). What else they "
                f"change: at the nominal pose {changed} ({unchanged} unchanged: other films); the nominal probes read x "
                f"{probe_m * UM:+.2f} um off (the end at {(paper.SCAN_END_M + probe_m) * UM:.2f} um); with the controller's model "
                f"keeping the nominal gaps the scan runs at {slope * UM:.4f} um/s ({slope / paper.SCAN_VELOCITY_M_S - 1:+.1%}) and "
                f"{worst * NM:.1f} nm from its best-fit line ({worst / paper.SCAN_MAX_ERROR_M:.1f} x the paper's < "
                f"{paper.SCAN_MAX_ERROR_M * NM:g} nm), a6's current at its end {scan['i_a6'][-1] * 1e3:.1f} mA "
                f"(nominal {i_nominal * 1e3:.1f})",
                "fitted: 0", f"{FIT_TOLERANCE:g} (the fit)", REPRODUCES,
                "the gaps were derived from these two b_xx values, so agreement proves nothing; two numbers fix two errors but not "
                "which elements carry them; x is the platen's true pose, as a model with the fitted gaps would give it. The scan's "
                "deviation is a prediction only if the paper's controller kept the nominal gaps; the paper says Fig. 8 shows its "
                "fitted estimates' success, so its controller may have had them (then the deviation is what they missed)",
                figure=figure, checks=checks, kind=CALIBRATED, data=data)


def angstrom_scan_fitted(out: Path, quick: bool) -> list[Item]:
    """Fig. 8's cause calibrated back: the scan made with ``SCAN_GAP_ERRORS`` (the twin as it runs:
    probe noise, the ADC and the DAC), fitted by ``maglev-twin fit``'s method (``twin.fit``) for
    the two null-gap errors, starting from the nominal gaps. A task of its own (the fit runs the
    scan ~20 times)."""
    from twin.commands import command_from_dict
    from twin.fit import Observation, fit, replicate
    from twin.rigs.angstrom import paper
    from twin.schedule import Schedule, run_schedule

    duration = SETTLE_S + round((paper.SCAN_START_M - paper.SCAN_END_M) / -paper.SCAN_VELOCITY_M_S, 6)
    commands = ((SETTLE_S, command_from_dict({"mode": "velocity"})), (SETTLE_S, command_from_dict({"setpoint": {"v_x": paper.SCAN_VELOCITY_M_S}})))
    recorded = Schedule("angstrom", duration, 3, {"mode": "position", "setpoint.x": paper.SCAN_START_M, **SCAN_GAP_ERRORS}, commands)
    block, _, _ = run_schedule(recorded)
    assert block is not None
    channels = tuple(c for c in block.channels if c.startswith(("measured/", "current/")))
    ticks = np.arange(len(block)) + block.seq
    observation = Observation(Schedule("angstrom", duration, 3, {"mode": "position", "setpoint.x": paper.SCAN_START_M}, commands),
                              channels, ticks, block.data[:, [block.channels.index(c) for c in channels]])
    result = fit(observation, tuple(SCAN_GAP_ERRORS))
    replicate(observation, result)
    checks, parts = [], []
    for name, true in SCAN_GAP_ERRORS.items():
        estimate, uncertainty = result.estimates.get(name, np.nan), result.uncertainty.get(name, np.inf)
        checks.append((estimate, true, 3 * uncertainty / abs(true)))
        parts.append(f"{name.removeprefix('params.')} = {estimate * UM:.4f} +- {uncertainty * NM:.1f} nm (made with {true * UM:g} um)")
    return [Item("angstrom", "fig-8-fit", "Fig. 8's cause fitted back: the null-gap errors from a scan made with them",
                 "the scan's repeatable pattern comes from null gaps that differed from nominal (Fig. 8)",
                 f"{'; '.join(parts)}; rank {result.rank} of 2, {result.evaluations} runs of the model",
                 ", ".join(f"{(e - t) / (c * abs(t) / 3):+.1f} uncertainties" for e, t, c in checks), "3 uncertainties",
                 verdict_of(checks), "the twin fitting a scan of itself: it shows that such a scan identifies both errors, and how "
                 "well; the paper's own gaps are not printed, so this cannot be its numbers", kind=CONSISTENCY,
                 data={f"{n.removeprefix('params.')}": result.estimates.get(n, np.nan) for n in SCAN_GAP_ERRORS})]
