"""Linear analysis of a rig at its operating point, from the twin's own plant and controller.

- open loop: the analytic Jacobian (A, B) of the rig's continuous plant, checked against
  central finite differences of the same ``plant_rhs``;
- closed loop (continuous): A + B K with the rig's controller written as state feedback, as
  the papers analyse it;
- closed loop (sampled): the Jacobian of one controller tick of the simulator itself
  (sampling, zero-order hold, filters, delays), its eigenvalues z mapped to s = ln(z) / T.

Poles are in rad/s.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from twin.commands import Settings
from twin.rig import Rig


def finite_difference_jacobian(f: Callable[[np.ndarray], np.ndarray], x: np.ndarray, rel_step: float = 1e-6) -> np.ndarray:
    """Central-difference Jacobian of f at x, step ``rel_step * max(|x_i|, 1e-3)`` per entry."""
    x = np.asarray(x, dtype=float)
    f0 = np.asarray(f(x))
    jac = np.zeros((f0.size, x.size))
    for i in range(x.size):
        h = rel_step * max(abs(x[i]), 1e-3)
        dx = np.zeros_like(x)
        dx[i] = h
        jac[:, i] = (np.asarray(f(x + dx)) - np.asarray(f(x - dx))) / (2 * h)
    return jac


class _Quiet:
    """Stands in for the twin's generator: no sensor noise in the linearization."""

    @staticmethod
    def standard_normal(shape: Any) -> np.ndarray:
        return np.zeros(shape)


def _pairs(values: np.ndarray) -> list[list[float]]:
    ordered = sorted(np.asarray(values, dtype=complex), key=lambda v: (v.real, v.imag))
    return [[float(v.real), float(v.imag)] for v in ordered]


@dataclass(frozen=True)
class Linearization:
    """The rig linearized at its operating point (SI units, rad/s).

    Attributes:
        state_names, input_names: labels of the rows/columns of A and B.
        x0, u0: operating point.
        a, b: analytic plant Jacobians.
        a_fd, b_fd: the same by finite differences.
        k: controller as state feedback (du = K dx).
        phi: Jacobian of one sampled controller tick (full simulator state).
        dt_s: controller period, s.
    """

    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    x0: np.ndarray
    u0: np.ndarray
    a: np.ndarray
    b: np.ndarray
    a_fd: np.ndarray
    b_fd: np.ndarray
    k: np.ndarray
    phi: np.ndarray
    dt_s: float

    @property
    def open_loop_poles(self) -> np.ndarray:
        return np.linalg.eigvals(self.a)

    @property
    def closed_loop_poles(self) -> np.ndarray:
        return np.linalg.eigvals(self.a + self.b @ self.k)

    @property
    def sampled_closed_loop_poles(self) -> np.ndarray:
        """Poles of the sampled loop as s = ln(z)/T; controller states that settle in one tick
        (z = 0) have no finite s and are left out."""
        z = np.linalg.eigvals(self.phi)
        z = z[np.abs(z) > 1e-9]
        return np.log(z.astype(complex)) / self.dt_s

    @property
    def jacobian_error(self) -> float:
        """Largest |analytic - finite difference| over A and B, relative to the largest entry."""
        scale = max(np.abs(self.a).max(), np.abs(self.b).max(), 1e-300)
        return float(max(np.abs(self.a - self.a_fd).max(), np.abs(self.b - self.b_fd).max()) / scale)


def linearize(rig: Rig, settings: Settings) -> Linearization:
    """Linearize ``rig`` under ``settings`` (its current mode, gains, setpoints, params)."""
    point = rig.operating_point(settings)
    plant_ix, full_ix = rig.analysis_indices(settings)
    x0, u0 = point.state, point.inputs
    a_full, b_full = rig.plant_jacobian(x0, u0, settings)
    a_fd_full = finite_difference_jacobian(lambda x: rig.plant_rhs(x, u0, settings), x0)
    b_fd_full = finite_difference_jacobian(lambda u: rig.plant_rhs(x0, u, settings), u0)
    sub = np.ix_(plant_ix, plant_ix)
    k = rig.feedback_matrix(settings)[:, plant_ix]

    base = rig.steady_state(point, settings)
    quiet = _Quiet()
    no_disturbance = np.zeros(len(rig.info.disturbances))

    def tick(values: np.ndarray) -> np.ndarray:
        state = base.copy()
        state[full_ix] = values
        after, _ = rig.advance(state, settings, no_disturbance, 1, quiet)  # type: ignore[arg-type]
        return after[full_ix]

    phi = finite_difference_jacobian(tick, base[full_ix], rel_step=1e-7)
    return Linearization(
        state_names=tuple(rig.plant_state_names[i] for i in plant_ix),
        input_names=rig.input_names,
        x0=x0[plant_ix],
        u0=u0,
        a=a_full[sub],
        b=b_full[plant_ix, :],
        a_fd=a_fd_full[sub],
        b_fd=b_fd_full[plant_ix, :],
        k=k,
        phi=phi,
        dt_s=rig.info.dt_s,
    )


def analyze(rig: Rig, settings: Settings) -> dict[str, Any]:
    """The ``analyze --json`` report (DESIGN.md): operating point, gains and poles ([re, im],
    rad/s), plus the sampled loop's poles and the Jacobian check."""
    lin = linearize(rig, settings)  # raises ConflictError where there is no operating point
    operating_point = dict(zip(lin.state_names, lin.x0.tolist()))
    operating_point.update(zip(lin.input_names, lin.u0.tolist()))
    return {
        "rig": rig.info.name,
        "mode": settings.mode,
        "setpoint": dict(settings.setpoint),
        "operating_point": operating_point,
        "gains": dict(settings.gain),
        "open_loop_poles": _pairs(lin.open_loop_poles),
        "closed_loop_poles": _pairs(lin.closed_loop_poles),
        "sampled_closed_loop_poles": _pairs(lin.sampled_closed_loop_poles),
        "controller_rate_hz": rig.info.tick_rate_hz,
        "jacobian_relative_error": lin.jacobian_error,
        **rig.analysis_extras(settings),
    }
