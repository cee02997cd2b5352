"""The rig contract: what every rig module under ``twin/rigs/`` provides.

A rig is frozen parameters plus functions of explicit state (CONVENTIONS.md 1): the simulator
owns the state array and hands it in; the rig never keeps mutable state of its own. ``advance``
runs whole controller ticks and everything inside them (sensor chains faster than the
controller, computational delays, plant substeps), so that rigs with very different timing fit
one simulator.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from twin.catalog import RigInfo
from twin.commands import Settings


@dataclass(frozen=True)
class OperatingPoint:
    """An equilibrium of plant plus controller.

    Attributes:
        state: plant state at equilibrium, SI units, ordered as ``Rig.plant_state_names``.
        inputs: actuator inputs at equilibrium (e.g. coil currents, A), as ``Rig.input_names``.
    """

    state: np.ndarray
    inputs: np.ndarray


class Rig(ABC):
    """One rig: its catalog, its tick function and its linear analysis hooks.

    Subclasses set ``info``, ``state_names`` (the full simulator state: plant, controller memory,
    fault code), ``plant_state_names`` and ``input_names`` (the continuous plant for analysis),
    and ``fault_names`` (fault code -> text; 0 means no fault). Every rig publishes the channels
    ``mode`` (index into ``info.modes``) and ``fault`` (code).
    """

    info: RigInfo
    state_names: tuple[str, ...]
    plant_state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    fault_names: dict[int, str]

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
    ) -> tuple[np.ndarray, np.ndarray]:
        """Run ``n_ticks`` controller ticks.

        Args:
            state: full state at the start of the first tick (not modified).
            settings: settings in force for all these ticks.
            disturbance: one value per ``info.disturbances`` entry, held for all these ticks.
            n_ticks: number of ticks (>= 1).
            rng: the twin's seeded generator; a rig must draw the same amount per tick,
                so that results do not depend on how a run is cut into calls.

        Returns:
            The state after the last tick, and the samples: shape ``(n_ticks, n_channels)``,
            row k taken at the start of tick k (sensor reading and the output it produced).
        """

    def on_mode_change(self, state: np.ndarray, settings: Settings) -> np.ndarray:
        """State after switching to ``settings.mode``; by default the plant carries on."""
        return state

    def fault_code(self, state: np.ndarray) -> int:
        """Fault code held in ``state`` (0: none)."""
        return int(state[self.state_names.index("fault")])

    # Analysis hooks -------------------------------------------------------------------------
    @abstractmethod
    def operating_point(self, settings: Settings) -> OperatingPoint:
        """The equilibrium the controller of ``settings`` holds (plant state, inputs)."""

    @abstractmethod
    def plant_rhs(self, x: np.ndarray, u: np.ndarray, settings: Settings) -> np.ndarray:
        """Continuous plant: time derivative of the plant state, SI units per second."""

    @abstractmethod
    def plant_jacobian(self, x: np.ndarray, u: np.ndarray, settings: Settings) -> tuple[np.ndarray, np.ndarray]:
        """Analytic (A, B) of ``plant_rhs`` at (x, u)."""

    @abstractmethod
    def feedback_matrix(self, settings: Settings) -> np.ndarray:
        """Continuous-time controller as state feedback: du = K dx about the operating point."""

    def analysis_extras(self, settings: Settings) -> dict:
        """Rig-specific results for ``analyze`` (e.g. closed-form equilibria); default none."""
        return {}

    def analysis_indices(self, settings: Settings) -> tuple[list[int], list[int]]:
        """Which entries take part in the linear analysis of ``settings.mode``.

        Returns:
            Indices into the plant state (for A, B) and into the full simulator state (for the
            sampled closed loop). Default: all plant states, and every full-state entry but
            ``fault``.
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
