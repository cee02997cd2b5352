"""Calibrating a twin from a recording of its rig: the calibrated params (``SettingSpec.calibrated``)
that make the twin's plant match what was recorded (``maglev-twin fit``).

**Output error, in closed loop.** The model is the twin itself: the recorded run is simulated
again from its start with the recorded commands (setpoints, gains, disturbances, resets) and the
twin's own controller in the loop, and the residuals are the recorded sensor readings and
actuator currents (the rig's io channels, ``Rig.external``) minus the model's. Chosen over
prediction error because it needs no noise model and no estimator tuning, and every residual is
the plant's own physics; the closed loop keeps the unstable plant's model from diverging, as it
kept the rig. What it needs is the rig under the twin's own controller (a span in mode external is
refused: its controller's answers are not in the recording); shadow mode's estimator follows a rig
under any controller.

The model is run without its noise (``SMOOTH_MODEL``): it predicts the rig's mean behaviour, and
the recorded noise and the loop's answer to it are the residual. That residual is coloured: the
loop moves the body with the noise it feeds back (the balls' PM moves 22 um rms under 10 um of
sensor noise), slowly, so successive residuals are far from independent and the white-residual
formula's standard errors are several times too small. The covariance is therefore the
sandwich H^-1 S H^-1 with S the Newey-West (Bartlett) long-run covariance of the per-sample
gradient (``hac_covariance``), over a lag window read off the residuals' own autocorrelation.

**What a recording cannot tell apart** is read off the Jacobian's singular values: a direction
of the parameters (scaled to their typical size) along which the residuals do not change is not
identified. A parameter in such a direction gets that answer, with the combination the recording
does fix, never a number.

Pure: the model's runs go through ``evaluate`` (the caller's, over processes; default: here, one by one).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from twin.catalog import SettingSpec
from twin.commands import Command, SetParams
from twin.errors import ValidationError
from twin.rigs import make_rig
from twin.schedule import Schedule, run_schedule

SMOOTH_MODEL = {"params.sensor_noise": 0.0, "params.dac_quantization": 0.0, "params.adc_quantization": 0.0}
"""Settings of the model's runs, where the rig has them: no sensor noise, exact currents and
readings. A converter's rounding in the loop makes the model a staircase in the params (the
Angstrom's 1.53 nm ADC code is as large as the effect of a 0.1 % change of its null gaps)."""
RANK_RTOL = 1e-4
"""A singular value of the scaled Jacobian below this fraction of the largest: a direction the
recording does not see. An exact degeneracy (two charges that enter only as their product) sits
at the finite differences' accuracy, ~1e-5; one the recording merely sees poorly is reported by
its standard errors and correlations instead."""
FD_STEP = 1e-5
"""Forward-difference step, in units of each parameter's scale (``param_scale``). The model is
smooth (``SMOOTH_MODEL``; the spans at a limit are not compared), so the step can be this small:
its error, ~1e-5 of the derivative, is what separates an exact degeneracy from a weak one
(``RANK_RTOL``)."""
HAC_CORRELATION = 0.05
"""Residual autocorrelation below which lags count as uncorrelated (``correlation_lags``)."""
UNIDENTIFIED_WEIGHT = 0.05
"""A parameter with at least this weight (squared component) in an unseen direction is not identified."""


@dataclass(frozen=True)
class Observation:
    """A recorded run, as the model runs it again.

    Attributes:
        schedule: the run from its start: seed, settings at start, commands at their times.
        channels: the recorded channels compared (sensor readings, currents).
        ticks: (n,) the controller tick of each recorded sample.
        measured: (n, len(channels)) the recorded values, SI units (NaN: not recorded).
    """

    schedule: Schedule
    channels: tuple[str, ...]
    ticks: np.ndarray
    measured: np.ndarray


@dataclass
class FitResult:
    """What ``fit`` found. Values in SI units, keyed by dotted param name (``params.m4_wb``)."""

    rig: str
    version: str
    names: tuple[str, ...]
    start: dict[str, float]
    estimates: dict[str, float]
    """The identified params' estimates (the unidentified ones are left out)."""
    standard_errors: dict[str, float]
    correlation: list[list[float]]
    """Between the identified params, in ``identified`` order."""
    identified: tuple[str, ...]
    unidentified: dict[str, str]
    """Param -> why the recording cannot tell it (the combination it does fix)."""
    rank: int
    condition: float
    singular_values: list[float]
    residual_rms: dict[str, dict[str, float]]
    """Channel -> {"before", "after"}: RMS of recorded minus model, its unit."""
    correlation_lags: int
    """The residuals' correlation window (samples) the covariance is computed over."""
    error_inflation: float
    """How much larger the standard errors are than the white-residual formula's (RMS over params)."""
    samples: int
    evaluations: int
    advice: list[str] = field(default_factory=list)
    unconverged: str = ""
    """Why the optimizer stopped short (scipy's message); empty: it converged."""
    replicate_shift: dict[str, float] = field(default_factory=dict)
    """Per identified param, how far a replicate's estimate moved from this one (``replicate``)."""
    uncertainty: dict[str, float] = field(default_factory=dict)
    """Per identified param: sqrt(standard error^2 + replicate shift^2), SI: what to read the
    estimate with (the standard error covers the noise, the shift also the model's simplifications)."""

    def as_dict(self) -> dict[str, Any]:
        out = dict(self.__dict__)
        out["names"], out["identified"] = list(self.names), list(self.identified)
        return out


def calibrated_params(rig_name: str) -> dict[str, SettingSpec]:
    """The rig's calibrated params by dotted name."""
    return {f"params.{p.name}": p for p in make_rig(rig_name).info.params if p.calibrated}


def check_names(rig_name: str, names: Iterable[str], field_name: str = "--params") -> tuple[str, ...]:
    """Dotted names (``m4_wb`` or ``params.m4_wb``) of calibrated params of the rig.

    Raises:
        ValidationError: an unknown name, or one that is not calibrated (names the field).
    """
    known = calibrated_params(rig_name)
    out = []
    for name in names:
        dotted = name if name.startswith("params.") else f"params.{name}"
        if dotted not in known:
            raise ValidationError(field_name, f"{name!r} is not a calibrated param of rig {rig_name}; "
                                              f"they are: {', '.join(k.removeprefix('params.') for k in known)}")
        if dotted not in out:
            out.append(dotted)
    if not out:
        raise ValidationError(field_name, "name at least one param to fit")
    return tuple(out)


def param_scale(spec: SettingSpec) -> float:
    """A parameter's typical size, SI: its default, or a twentieth of its range where that is 0."""
    return abs(spec.default) if spec.default else (spec.maximum - spec.minimum) / 20.0


def model_run(observation: Observation, values: Mapping[str, float]) -> np.ndarray:
    """The model's channels at the recorded ticks, (n, len(channels)), with the params ``values``
    (dotted) in place of the recording's (commands that set them are dropped). Every other
    setting is the recording's: a twin's recording says what it ran with, the params not fitted
    among them."""
    return _run_at_ticks(observation, values, smooth=True)


def _run_at_ticks(observation: Observation, values: Mapping[str, float], *, smooth: bool, seed: int | None = None) -> np.ndarray:
    """The recorded run with ``values`` in place (their commands dropped), ``SMOOTH_MODEL`` on
    where ``smooth``, sampled at the recorded ticks."""
    schedule = observation.schedule
    rig = make_rig(schedule.rig)
    present = {f"params.{p.name}" for p in rig.info.params}
    smoothing = {k: v for k, v in SMOOTH_MODEL.items() if k in present} if smooth else {}
    settings = {**schedule.settings, **values, **smoothing}
    fixed = {name.removeprefix("params.") for name in (*values, *smoothing)}
    commands = tuple((t, command) for t, command in ((t, _without(command, fixed)) for t, command in schedule.commands) if command is not None)
    run = replace(schedule, settings=settings, commands=commands, seed=schedule.seed if seed is None else seed)
    block, _, _ = run_schedule(run, rig=rig)
    assert block is not None
    columns = [block.channels.index(name) for name in observation.channels]
    rows = np.clip(observation.ticks - block.seq, 0, len(block) - 1)
    return block.data[rows][:, columns]


def _without(command: Command, names: set[str]) -> Command | None:
    """``command`` less what it sets of the params ``names`` (None: nothing left)."""
    if not isinstance(command, SetParams):
        return command
    kept = {k: v for k, v in command.values.items() if k not in names}
    return SetParams(kept) if kept else None


def noise_scale(measured: np.ndarray) -> np.ndarray:
    """Per channel, a robust estimate of its white noise (the MAD of successive differences over
    sqrt 2), so that channels of different units weigh alike; a floor where a channel is smooth.
    Where most steps are zero (a DAC's code held: the Angstrom's currents) the MAD is 0 and the
    floor gives the channel a large weight. Kept: those currents are the most telling channels
    of its null gaps (weighted by their quantization instead, a scan's fit came out 3-100 times
    less precise), and the standard errors and replicates measure the precision whatever the weights."""
    scales = np.empty(measured.shape[1])
    for c in range(measured.shape[1]):
        x = measured[:, c][np.isfinite(measured[:, c])]
        d = np.diff(x)
        mad = 1.4826 * np.median(np.abs(d - np.median(d))) / np.sqrt(2) if len(d) else 0.0
        floor = 1e-6 * max(float(np.max(np.abs(x))) if len(x) else 0.0, 1e-300)
        scales[c] = max(mad, floor)
    return scales


def correlation_lags(residuals: np.ndarray, max_lag: int) -> int:
    """The lag (samples) after which every channel's residual autocorrelation has stayed below
    ``HAC_CORRELATION``: the Newey-West window is twice it (at least 1, at most ``max_lag``)."""
    longest = 0
    for c in range(residuals.shape[1]):
        r = np.nan_to_num(residuals[:, c])
        if not np.any(r):
            continue
        r = r - r.mean()
        n = len(r)
        spectrum = np.fft.rfft(r, 2 * n)
        acf = np.fft.irfft(spectrum * np.conj(spectrum))[: min(max_lag, n - 1)]
        acf = acf / acf[0]
        above = np.flatnonzero(np.abs(acf) >= HAC_CORRELATION)
        longest = max(longest, int(above[-1]) if len(above) else 0)
    return int(min(max_lag, max(1, 2 * longest)))


def hac_covariance(scores: np.ndarray, lags: int) -> np.ndarray:
    """Newey-West long-run covariance (p, p) of the per-sample gradients ``scores`` (n, p):
    sum over |l| <= lags of (1 - |l| / (lags + 1)) Gamma_l, Gamma_l = sum_t g_t g_{t+l}^T."""
    n, p = scores.shape
    lags = min(lags, n - 1)  # beyond, the circular correlation would wrap
    spectra = np.fft.rfft(scores, 2 * n, axis=0)
    out = np.zeros((p, p))
    weights = 1.0 - np.arange(lags + 1) / (lags + 1)
    for i in range(p):
        for j in range(i, p):
            cross = np.fft.irfft(np.conj(spectra[:, i]) * spectra[:, j], axis=0)  # cross[l] = sum_t g_i[t] g_j[t + l]
            value = weights[0] * cross[0] + float(np.sum(weights[1:] * (cross[1:lags + 1] + cross[-1:-lags - 1:-1])))
            out[i, j] = out[j, i] = value
    return out


Evaluate = Callable[[list[dict[str, float]]], Iterable[np.ndarray]]
"""Runs of the model (``model_run``) for a list of param values, in order."""


class _Model:
    """The weighted residuals of the observation as a function of the scaled parameters, each
    point's Jacobian computed with it in one parallel batch (``evaluate``): the optimizer asks for
    the residual and then, at an accepted point, the Jacobian at that same point."""

    def __init__(self, observation: Observation, names: Sequence[str], center: np.ndarray, scale: np.ndarray, lower: np.ndarray,
                 upper: np.ndarray, evaluate: Evaluate) -> None:
        self.observation, self.names, self.center, self.scale, self.evaluate = observation, tuple(names), center, scale, evaluate
        self.lower, self.upper = lower, upper
        self.weights = 1.0 / noise_scale(observation.measured)
        self.mask = np.isfinite(observation.measured)
        self.evaluations = 0
        self._cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def values(self, theta: np.ndarray) -> dict[str, float]:
        return {name: float(v) for name, v in zip(self.names, self.center + theta * self.scale)}

    def residual_of(self, outputs: np.ndarray) -> np.ndarray:
        diff = np.where(self.mask, outputs - self.observation.measured, 0.0)
        return (np.nan_to_num(diff, nan=0.0) * self.weights).ravel()

    def _at(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = theta.tobytes()
        if key not in self._cache:
            steps = np.where(theta + FD_STEP <= self.upper, FD_STEP, -FD_STEP)  # backward at the upper bound
            points = [theta, *(theta + h * e for h, e in zip(steps, np.eye(len(theta))))]
            runs = [self.residual_of(r) for r in self.evaluate([self.values(p) for p in points])]
            self.evaluations += len(points)
            jac = np.column_stack([(run - runs[0]) / h for h, run in zip(steps, runs[1:])])
            self._cache = {key: (runs[0], jac)}
        return self._cache[key]

    def residual(self, theta: np.ndarray) -> np.ndarray:
        return self._at(theta)[0]

    def jacobian(self, theta: np.ndarray) -> np.ndarray:
        return self._at(theta)[1]


def _model_about(observation: Observation, names: Sequence[str], values: Mapping[str, float], evaluate: Evaluate | None) -> _Model:
    """The scaled model of ``names`` centred on ``values`` (the catalog's default where a name has
    none), its bounds the params' ranges; ``evaluate`` None: the model's runs here, one by one."""
    specs = calibrated_params(observation.schedule.rig)
    center = np.array([float(values.get(n, specs[n].default)) for n in names])
    scale = np.array([param_scale(specs[n]) for n in names])
    lower = np.array([(specs[n].minimum - c) / s for n, c, s in zip(names, center, scale)])
    upper = np.array([(specs[n].maximum - c) / s for n, c, s in zip(names, center, scale)])
    if evaluate is None:
        def evaluate(points: list[dict[str, float]]) -> list[np.ndarray]:
            return [model_run(observation, v) for v in points]
    return _Model(observation, names, center, scale, lower, upper, evaluate)


def fit(observation: Observation, names: Sequence[str], *, evaluate: Evaluate | None = None,
        start: Mapping[str, float] | None = None) -> FitResult:
    """Estimate the calibrated params ``names`` (dotted) from ``observation``; see the module.
    ``evaluate``: runs of the model, ``model_run`` for each of a list of param values (the
    caller's pool; default: here, one after the other). ``start``: where to begin (default: the
    catalog's, the paper's values)."""
    rig = make_rig(observation.schedule.rig)
    names = check_names(rig.info.name, names)
    model = _model_about(observation, names, start or {}, evaluate)
    center, scale, lower, upper = model.center, model.scale, model.lower, model.upper
    before = model.residual(np.zeros(len(names)))
    solution = least_squares(model.residual, np.zeros(len(names)), jac=model.jacobian, bounds=(lower, upper), x_scale=1.0,
                             method="trf", xtol=1e-10, ftol=1e-10, gtol=1e-10, max_nfev=50)
    theta = solution.x
    after, jac = model.residual(theta), model.jacobian(theta)
    n_used = int(model.mask.sum())
    shape = (*observation.measured.shape, len(names))
    lags = correlation_lags(after.reshape(observation.measured.shape), max_lag=max(1, len(observation.ticks) // 4))
    result = _statistics(names, jac, after, n_used, scale, center, lags, shape)
    estimates = model.values(theta)
    before_rms = _rms(before, model)
    after_rms = _rms(after, model)
    return FitResult(
        rig=rig.info.name, version=rig.info.version, names=tuple(names), start=model.values(np.zeros(len(names))),
        estimates={n: estimates[n] for n in result["identified"]},
        standard_errors=result["standard_errors"], correlation=result["correlation"], identified=result["identified"],
        unidentified=result["unidentified"], rank=result["rank"], condition=result["condition"],
        singular_values=result["singular_values"],
        residual_rms={c: {"before": before_rms[i], "after": after_rms[i]} for i, c in enumerate(observation.channels)},
        correlation_lags=lags, error_inflation=result["inflation"], samples=n_used, evaluations=model.evaluations,
        unconverged="" if solution.status > 0 else f"not converged: {solution.message}",
    )


REPLICATES = 2
"""Replicates a fit is checked with (``replicate``)."""


def replicate(observation: Observation, result: FitResult, *, evaluate: Evaluate | None = None) -> None:
    """Check ``result`` by fitting replicates the same way: the twin as estimated, with what the
    model leaves out (its noise, other seeds than the recording's; its converters), run over the
    recorded commands and compared where the recording was. How far the replicates' estimates
    move from the truth they were made with (RMS over ``REPLICATES``) is the error of such a fit,
    the model's simplifications included (on the Angstrom, the DAC's rounding moves C by a few
    ppm, several standard errors); ``result.replicate_shift`` and ``result.uncertainty`` get it."""
    if not result.estimates:
        return
    truth = {**result.start, **result.estimates}
    shifts: dict[str, list[float]] = {name: [] for name in result.identified}
    for k in range(1, REPLICATES + 1):
        synthetic = _run_at_ticks(observation, truth, smooth=False, seed=observation.schedule.seed + k)
        synthetic[~np.isfinite(observation.measured)] = np.nan
        again = fit(replace(observation, measured=synthetic), result.identified, evaluate=evaluate, start=truth)
        for name in result.identified:
            shifts[name].append(again.estimates[name] - truth[name] if name in again.estimates else float("inf"))
        result.evaluations += again.evaluations
    for name, values in shifts.items():
        result.replicate_shift[name] = float(np.sqrt(np.mean(np.square(values))))
        result.uncertainty[name] = float(np.hypot(result.standard_errors[name], result.replicate_shift[name]))


def _rms(weighted: np.ndarray, model: _Model) -> list[float]:
    """Per channel, the RMS of recorded minus model, SI (from the weighted residual vector)."""
    per = weighted.reshape(model.observation.measured.shape) / model.weights[None, :]
    return [float(np.sqrt(np.sum(per[:, c] ** 2) / max(1, model.mask[:, c].sum()))) for c in range(per.shape[1])]


def _statistics(names: Sequence[str], jac: np.ndarray, residual: np.ndarray, n: int, scale: np.ndarray, center: np.ndarray,
                lags: int, shape: tuple[int, int, int]) -> dict[str, Any]:
    """Rank, condition, the unseen directions and, on the seen ones, standard errors (SI) and
    correlations: cov = H^+ S H^+ on the identified subspace, H = J^T J (J scaled, weighted), S
    the long-run covariance of the per-sample gradients (``hac_covariance``)."""
    _, sv, vt = np.linalg.svd(jac, full_matrices=False)
    seen = sv > RANK_RTOL * sv[0] if len(sv) and sv[0] > 0 else np.zeros(len(sv), bool)
    rank = int(seen.sum())
    condition = float(sv[0] / sv[-1]) if len(sv) and sv[-1] > 0 else float("inf")
    unseen = vt[~seen]
    weight = np.sum(unseen**2, axis=0) if len(unseen) else np.zeros(len(names))
    unidentified = {}
    for i, name in enumerate(names):
        if weight[i] >= UNIDENTIFIED_WEIGHT:
            direction = unseen[np.argmax(np.abs(unseen[:, i]))]
            unidentified[name] = _combination(names, np.where(center != 0, direction * scale / np.where(center != 0, center, 1.0), direction))
    identified = tuple(n for n in names if n not in unidentified)
    inverse = (vt[seen].T / sv[seen] ** 2) @ vt[seen] if rank else np.zeros((len(names), len(names)))
    scores = (jac * residual[:, None]).reshape(shape).sum(axis=1)  # per sample: sum over channels of J r
    cov = inverse @ hac_covariance(scores, lags) @ inverse * np.outer(scale, scale)
    white = float(residual @ residual) / max(1, n - rank) * inverse * np.outer(scale, scale)
    index = [names.index(n) for n in identified]
    sub = cov[np.ix_(index, index)]
    se = np.sqrt(np.maximum(np.diag(sub), 0.0))
    white_se = np.sqrt(np.maximum(np.diag(white[np.ix_(index, index)]), 0.0))
    inflation = float(np.sqrt(np.mean((se / white_se) ** 2))) if len(se) and np.all(white_se > 0) else 1.0
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = np.where(np.outer(se, se) > 0, sub / np.outer(se, se), 0.0)
    return {"rank": rank, "condition": condition, "singular_values": [float(s) for s in sv], "identified": identified,
            "unidentified": unidentified, "standard_errors": {n: float(e) for n, e in zip(identified, se)},
            "correlation": [[round(float(c), 6) for c in row] for row in corr], "inflation": inflation}


def _combination(names: Sequence[str], direction: np.ndarray) -> str:
    """The unseen ``direction`` in words (relative changes; scaled ones for a param whose
    value is 0): what the recording fixes instead."""
    direction = direction / max(float(np.max(np.abs(direction))), 1e-300)
    parts = [(names[i], direction[i]) for i in np.argsort(-np.abs(direction)) if abs(direction[i]) > 0.1]
    if len(parts) == 1:
        return f"the recording does not see {parts[0][0].removeprefix('params.')} at all: excite what it acts on, or fix it"
    if len(parts) == 2 and abs(abs(parts[0][1]) - abs(parts[1][1])) < 0.1:
        (a, _), (b, _) = sorted(parts, key=lambda part: names.index(part[0]))  # in the order asked for
        together = np.sign(parts[0][1]) == np.sign(parts[1][1])
        short = a.removeprefix("params."), b.removeprefix("params.")
        # The same relative change of both keeps their ratio; opposite ones keep their product.
        return (f"only {short[0]} / {short[1]} is identified: the recording sees the two change together" if together else
                f"only the product {short[0]} x {short[1]} is identified: the recording sees one's change undo the other's")
    terms = " ".join(f"{v:+.2f} {n.removeprefix('params.')}" for n, v in parts)
    return f"the recording does not see the relative changes {terms} (together): fix all but one of them, or excite what separates them"


ADVICE_RUN_S = 4.0
"""Length of each candidate experiment ``advise`` tries, s."""


def advise(rig_name: str, names: Sequence[str], values: Mapping[str, float]) -> list[str]:
    """What recording would tell the params ``names`` apart: for each of the rig's modes that
    the twin controls, a 4 s run with setpoint steps, with force pulses, and with both, is
    simulated about ``values`` and its Jacobian's rank computed (on the io channels, each
    scaled to its own spread). The first full-rank design of each mode is said; none at all:
    the params are an exact symmetry of the model, and another measurement must fix one."""
    rig = make_rig(rig_name)
    names = tuple(names)
    channels = io_channels(rig)
    lines = []
    for mode in rig.info.modes:
        try:
            rig.operating_point(_settled(rig, {"mode": mode.name}))
        except Exception:  # open loop, external, off: no operating point the twin's controller holds
            continue
        for label, commands in _excitations(rig, mode):
            schedule = Schedule(rig_name, ADVICE_RUN_S, 0, {"mode": mode.name}, commands)
            block, _, _ = run_schedule(schedule, rig=rig)
            assert block is not None
            present = [c for c in channels if c in block.channels and np.isfinite(block.column(c)).all()]
            observation = Observation(schedule, tuple(present), np.arange(len(block)), block.data[:, [block.channels.index(c) for c in present]])
            rank = _rank(observation, names, values)
            if rank == len(names):
                lines.append(f"mode {mode.name} with {label} separates them (rank {rank} of {len(names)} in {ADVICE_RUN_S:g} s)")
                break
    if not lines:
        lines.append("no recording of the rig's sensors and currents separates them in any mode: the model has an exact symmetry "
                     "there; fix one of them from another measurement (weigh the body, measure the field) and fit the others")
    return lines


def _settled(rig: Any, settings: Mapping[str, Any]) -> Any:
    from twin.simulator import Simulator

    return Simulator(rig, settings=settings).settings


def io_channels(rig: Any) -> tuple[str, ...]:
    """The channels a rig exchanges with a controller: its sensor readings, its currents."""
    spec = rig.external
    return (*spec.sensors, *(a.name for a in spec.actuators)) if spec is not None else ()


def _excitations(rig: Any, mode: Any) -> list[tuple[str, tuple[tuple[float, Command], ...]]]:
    """Candidate designs for ``mode``: setpoint steps (1 % of each free axis' travel, one axis
    a second), force pulses (each disturbance input at its default for 50 ms, one a second), both."""
    from twin.commands import Disturb, SetSetpoint

    steps = tuple((0.5 + k, SetSetpoint({s.name: s.default + 0.01 * (s.maximum - s.minimum)}))
                  for k, s in enumerate(x for x in mode.setpoints if not x.derived))
    absent = set(mode.absent_inputs)
    pulses = tuple((0.75 + k, Disturb({d.name: d.default}, 0.05)) for k, d in enumerate(x for x in rig.info.disturbances if x.name not in absent))
    both = tuple(sorted(steps + pulses, key=lambda item: item[0]))
    return [("setpoint steps", steps), ("force pulses", pulses), ("setpoint steps and force pulses", both)]


def _rank(observation: Observation, names: tuple[str, ...], values: Mapping[str, float]) -> int:
    model = _model_about(observation, names, values, None)
    spread = np.nanstd(observation.measured, axis=0)
    model.weights = 1.0 / np.where(spread > 0, spread, 1.0)
    sv = np.linalg.svd(model.jacobian(np.zeros(len(names))), compute_uv=False)
    return int(np.sum(sv > RANK_RTOL * sv[0])) if len(sv) and sv[0] > 0 else 0
