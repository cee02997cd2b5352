"""The rig contract: what every rig module under ``twin/rigs/`` provides.

A rig is frozen parameters plus functions of explicit state (state passed in and returned, never hidden in the rig): the simulator
owns the state array and hands it in; the rig never keeps mutable state of its own, only a
cache of data derived from settings (``prepared``). ``advance`` runs whole controller ticks and
everything inside them (sensor chains faster than the controller, computational delays, plant
substeps), so that rigs with very different timing fit one simulator.

What a rig declares (the conformance suite, ``tests/test_conformance.py``, checks each):

- ``info``: the catalog (channels, modes, gains, params, disturbances, faults, alarms);
- ``state_names``: the full simulator state (plant, controller memory, ``fault`` word);
- ``plant_state_names`` / ``input_names``: the continuous plant for analysis;
- per tick, the channels ``mode``, ``fault`` (latching bits, ``info.faults``) and ``alarm``
  (bits raised and cleared tick by tick, ``info.alarms``);
- about an operating point, its controller as a linear system (``ControllerModel``), once
  continuous (the paper's analysis) and once as the twin samples it (``sampled_controller``).
"""

from __future__ import annotations

import functools
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from twin.blocks import zoh
from twin.catalog import RigInfo
from twin.commands import Settings, default_settings
from twin.external import ExternalSpec


def as_built(design: Any, values: Mapping[str, Any]) -> Any:
    """``design`` (a rig's frozen parameter dataclass, the paper's) with the fields ``values``
    replaced: the plant as built from its calibrated params (``SettingSpec.calibrated``). The
    same values give the same object (cached), so that what is derived from it is cached too."""
    return _replaced(design, tuple(sorted(values.items())))


@functools.lru_cache(maxsize=64)
def _replaced(design: Any, items: tuple[tuple[str, Any], ...]) -> Any:
    return replace(design, **dict(items))


@dataclass(frozen=True)
class OperatingPoint:
    """An equilibrium of plant plus controller.

    Attributes:
        state: plant state at equilibrium, SI units, ordered as ``Rig.plant_state_names``.
        inputs: actuator inputs at equilibrium (e.g. coil currents, A), as ``Rig.input_names``.
    """

    state: np.ndarray
    inputs: np.ndarray


@dataclass(frozen=True)
class ControllerModel:
    """A controller about its operating point, as a linear system from the plant's measured
    outputs to its actuator inputs (deviations from the operating point, SI units).

    Continuous (``dt_s`` None): xc' = A xc + B y, du = C xc + D y.
    Discrete (period ``dt_s``): xc[k+1] = A xc[k] + B y[k], du[k] = C xc[k] + D y[k], with
    y[k] sampled at the start of period k and du[k] applied ``delay_s`` later, held for a period.

    Oversampled sensors (``oversample`` N > 1, or a ``prefilter``; discrete controllers only):
    the sensors are sampled N times per period, at t_k + j T / N (j = 0..N-1), into a history
    of the L = len(prefilter) newest samples, and the controller's input is the FIR output
    yf[k] = sum_m prefilter[m] y[newest - m] over the history as it stands at t_k, i.e. over the
    samples taken before t_k (the DSP filters while the next period runs: one period of latency,
    on top of the filter's own group delay). ``prefilter`` None with N > 1 is plain decimation,
    taps [1.0] (the last sample before t_k). ``twin.analysis.sampled_closed_loop`` gives the
    exact convention and the state ordering. With the defaults (N = 1, no prefilter) y[k] is
    sampled at t_k and used at once, as above.

    Attributes:
        a, b, c, d: the state-space matrices (A may be 0 x 0: a static gain).
        measured: y = measured @ x, rows over the plant states taking part in the analysis.
        dt_s: sampling period, s; None for a continuous controller.
        delay_s: computational delay between sampling and output, s (0 <= delay < dt).
        state_names: names of the controller states, for reports.
        oversample: sensor samples per controller period (>= 1; > 1 needs a discrete controller).
        prefilter: FIR anti-alias taps over the sensor samples, taps[0] weighing the newest
            (the convention of ``twin.blocks.fir_output``), applied per measured channel;
            None: no filter. Needs a discrete controller.

    Raises:
        ValueError: ``oversample`` not an integer >= 1, ``prefilter`` not a finite non-empty
            1-D array, or either of them on a continuous controller.
        NotImplementedError: oversampling or a prefilter combined with ``delay_s`` > 0 (the
            analysis does not model an output delay inside the oversampled period).
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    measured: np.ndarray
    dt_s: float | None = None
    delay_s: float = 0.0
    state_names: tuple[str, ...] = ()
    oversample: int = 1
    prefilter: np.ndarray | None = None

    def __post_init__(self) -> None:
        if isinstance(self.oversample, bool) or not isinstance(self.oversample, int | np.integer) or self.oversample < 1:
            raise ValueError(f"oversample must be an integer >= 1, not {self.oversample!r}")
        object.__setattr__(self, "oversample", int(self.oversample))
        if self.prefilter is not None:
            taps = np.array(self.prefilter, dtype=float)  # a copy: the model stays frozen
            if taps.ndim != 1 or not len(taps) or not np.all(np.isfinite(taps)):
                raise ValueError("prefilter must be a non-empty 1-D array of finite taps")
            taps.flags.writeable = False
            object.__setattr__(self, "prefilter", taps)
        if self.oversampled:
            if self.dt_s is None:
                raise ValueError("oversample > 1 and prefilter need a discrete controller (dt_s)")
            if self.delay_s > 0.0:
                raise NotImplementedError("oversampled sensors with a computational delay (delay_s > 0)")

    @staticmethod
    def static(
        gain: np.ndarray,
        measured: np.ndarray,
        dt_s: float | None = None,
        delay_s: float = 0.0,
        *,
        oversample: int = 1,
        prefilter: np.ndarray | None = None,
    ) -> ControllerModel:
        """A static gain du = gain @ y (no controller states)."""
        gain = np.atleast_2d(np.asarray(gain, float))
        m, p = gain.shape
        return ControllerModel(
            np.zeros((0, 0)), np.zeros((0, p)), np.zeros((m, 0)), gain, np.asarray(measured, float), dt_s, delay_s,
            oversample=oversample, prefilter=prefilter,
        )

    @property
    def order(self) -> int:
        """Number of controller states (the oversampled sensor history is not counted)."""
        return self.a.shape[0]

    @property
    def oversampled(self) -> bool:
        """True where the sensors run faster than the controller or through a prefilter: the
        sampled loop then carries the sensor history (``twin.analysis.sampled_closed_loop``)."""
        return self.oversample > 1 or self.prefilter is not None

    @property
    def taps(self) -> np.ndarray:
        """The prefilter's taps, newest sample first; [1.0] (the newest sample) without one."""
        return self.prefilter if self.prefilter is not None else np.ones(1)

    def discretized(
        self, dt_s: float, delay_s: float = 0.0, *, oversample: int = 1, prefilter: np.ndarray | None = None
    ) -> ControllerModel:
        """This continuous controller sampled by a zero-order hold at ``dt_s``
        (scipy.signal.cont2discrete), as a digital implementation of it runs. A continuous model
        has no sensor chain of its own (``oversample`` and ``prefilter`` need a discrete one), so
        the digital implementation's is given here: ``oversample`` samples per period through
        ``prefilter`` (see the class doc)."""
        if self.dt_s is not None:
            raise ValueError("already discrete")
        phi, gamma = zoh(self.a, self.b, dt_s)
        return ControllerModel(
            phi, gamma, self.c, self.d, self.measured, dt_s, delay_s, self.state_names,
            oversample=oversample, prefilter=prefilter,
        )


@dataclass(frozen=True)
class FaultScenario:
    """How to provoke one fault, for the conformance suite: settings applied before t = 0, then
    commands (a schedule's ``commands`` entries, with ``t`` in s), over ``duration_s``."""

    settings: Mapping[str, Any] = field(default_factory=dict)
    commands: tuple[Mapping[str, Any], ...] = ()
    duration_s: float = 1.0


class Rig(ABC):
    """One rig: its catalog, its tick function and its analysis hooks (see the module doc)."""

    info: RigInfo
    state_names: tuple[str, ...]
    plant_state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    external: ExternalSpec | None = None
    """What mode ``external`` hands an external controller and takes back (``twin.external``);
    None: the rig has no such mode."""
    equilibrium_tolerance: float = 1e-6
    """Largest |plant_rhs| (SI units per second) accepted at an operating point."""
    prepared_cache_size: int = 16

    # ---------------------------------------------------------------------- settings hooks
    def complete_settings(self, settings: Settings, changed: frozenset[str], check: bool = True) -> Settings:
        """Derived settings and cross-field checks, after each accepted command.

        Args:
            settings: the settings the command leads to, each field already in range.
            changed: dotted names the command set (``{"gains.k1"}``, ``{"mode"}``, ``{"reset"}``,
                or ``{"*"}`` for defaults).
            check: False inside a unit of commands (``apply_commands``): derive what can be
                derived and raise nothing; the unit's last call checks.

        Returns:
            ``settings`` with derived values filled in (default: unchanged).

        Raises:
            ConflictError: naming the field, where the combination cannot be held. Never for
                ``{"reset"}``: a reset always succeeds.
        """
        return settings

    def on_mode_change(self, state: np.ndarray, settings: Settings) -> tuple[np.ndarray, Settings]:
        """State and settings right after switching to ``settings.mode`` (bumpless transfer may
        rewrite a setpoint); by default the plant carries on and the settings stay."""
        return state, settings

    def prepared(self, settings: Settings) -> Any:
        """``prepare(settings)``, computed once per distinct settings (they are hashable)."""
        cache: dict[Settings, Any] = self.__dict__.setdefault("_prepared_cache", {})
        try:
            return cache[settings]
        except KeyError:
            pass
        if len(cache) >= self.prepared_cache_size:
            cache.pop(next(iter(cache)))
        value = cache[settings] = self.prepare(settings)
        return value

    def prepare(self, settings: Settings) -> Any:
        """Data derived from settings that ``advance`` needs (coefficient arrays, c2d matrices,
        filter taps); called through ``prepared``. Default: none."""
        return None

    # ---------------------------------------------------------------------------- running
    @abstractmethod
    def initial_state(self, settings: Settings) -> np.ndarray:
        """Full simulator state after a reset with ``settings.active_params``."""

    @abstractmethod
    def advance(
        self,
        state: np.ndarray,
        settings: Settings,
        disturbance: np.ndarray,
        n_ticks: int,
        rng: np.random.Generator,
        ideal: bool = False,
        command: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Run ``n_ticks`` controller ticks.

        Args:
            state: full state at the start of the first tick (not modified).
            settings: settings in force for all these ticks.
            disturbance: one value per ``info.disturbances`` entry, held for all these ticks.
            n_ticks: number of ticks (>= 1).
            rng: the twin's seeded generator; a rig must draw the same amount per tick,
                so that results do not depend on how a run is cut into calls.
            ideal: sensor noise and quantization off (for analysis); ``rng`` is not used.
            command: in mode ``external``, the actuator command (``external.actuators``) held
                over these ticks in place of the rig's own controller output, through the same
                limits, delay and injected faults; the own controller still runs (a shadow, for
                a bumpless fallback). Ignored in the other modes.

        Returns:
            The state after the last tick, and the samples: shape ``(n_ticks, n_channels)``,
            row k taken at the start of tick k (sensor reading and the output it produced).
        """

    def tick_buffers(self, n_ticks: int, noise_per_tick: int, rng: np.random.Generator, ideal: bool) -> tuple[np.ndarray, np.ndarray]:
        """The tick kernel's inputs and outputs for ``advance``: standard-normal noise, shape
        (n_ticks, noise_per_tick), drawn from the twin's generator (the same amount per tick,
        whatever the cut) or zeros when ``ideal``; and the empty sample block."""
        noise = np.zeros((n_ticks, noise_per_tick)) if ideal else rng.standard_normal((n_ticks, noise_per_tick))
        return noise, np.empty((n_ticks, len(self.info.channels)))

    def warm_up(self) -> None:
        """Compile (or load from numba's cache) everything ``advance`` runs, without touching
        any twin's state or random stream."""
        settings = default_settings(self)
        for mode in self.info.mode_names:
            s = replace(settings, mode=mode)
            self.advance(self.initial_state(s), s, np.zeros(len(self.info.disturbances)), 1, np.random.default_rng(0))

    def fault_bits(self, state: np.ndarray) -> int:
        """The latched fault word held in ``state`` (bit k: ``info.faults[k]``; 0: none)."""
        return int(state[self.state_names.index("fault")])

    def fault_scenarios(self) -> dict[str, FaultScenario]:
        """For each fault name, a run that provokes it (the conformance suite replays them)."""
        return {}

    # --------------------------------------------------------------------------- analysis
    @abstractmethod
    def operating_point(self, settings: Settings) -> OperatingPoint:
        """The equilibrium the controller of ``settings`` holds (plant state, inputs).

        Raises:
            ConflictError: there is none (field ``operating_point``).
        """

    def operating_limits(self, point: OperatingPoint, settings: Settings) -> list[str]:
        """The rig's physical limits that ``point`` violates (amplifier range, a pole face, a
        sensor window, a stop), each as a sentence naming the limit; empty if none."""
        return []

    @abstractmethod
    def plant_rhs(self, x: np.ndarray, u: np.ndarray, settings: Settings) -> np.ndarray:
        """Continuous plant: time derivative of the plant state, SI units per second."""

    @abstractmethod
    def plant_jacobian(self, x: np.ndarray, u: np.ndarray, settings: Settings) -> tuple[np.ndarray, np.ndarray]:
        """Analytic (A, B) of ``plant_rhs`` at (x, u)."""

    @abstractmethod
    def controller_model(self, settings: Settings, point: OperatingPoint) -> ControllerModel:
        """The controller of ``settings.mode`` about ``point``, continuous, as the paper
        analyses it (``measured`` over the analysed plant states)."""

    def sampled_controller(self, settings: Settings, point: OperatingPoint) -> ControllerModel:
        """The controller as the twin runs it: discrete at the tick, with its delay. Default: the
        continuous model discretized by ZOH at the tick; rigs with their own discrete law (a
        filtered difference, a c2d with delay) override this. A rig that integrates a continuous
        controller with its plant inside each tick returns the continuous model (``dt_s`` None):
        the analysis then takes the loop's matrix exponential over the tick."""
        return self.controller_model(settings, point).discretized(self.info.dt_s)

    def analysis_indices(self, settings: Settings) -> tuple[list[int], list[int]]:
        """Which entries take part in the linear analysis of ``settings.mode``.

        Returns:
            Indices into the plant state (for A, B) and into the full simulator state (for the
            finite-difference check of one tick). Default: all plant states, and every
            full-state entry but ``fault``.
        """
        full = [i for i, name in enumerate(self.state_names) if name != "fault"]
        return list(range(len(self.plant_state_names))), full

    def steady_state(self, point: OperatingPoint, settings: Settings) -> np.ndarray:
        """Full simulator state resting at ``point`` (controller memory settled).

        Default: the initial state with the plant entries replaced; rigs whose controller
        remembers past measurements override this.
        """
        state = self.initial_state(settings)
        for name, value in zip(self.plant_state_names, point.state):
            state[self.state_names.index(name)] = value
        return state

    def analysis_extras(self, settings: Settings) -> dict:
        """Rig-specific results for ``analyze`` (e.g. closed-form equilibria); default none."""
        return {}
