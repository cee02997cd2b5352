"""Linear analysis of a rig at its operating point, from the twin's own plant and controller.

- operating point: the rig's equilibrium, checked: the plant's residual there (a point that is
  not an equilibrium is refused) and the rig's physical limits (amplifier range, pole face,
  sensor windows, stops: a point outside them is refused, naming the limit);
- open loop: the analytic Jacobian (A, B) of the rig's continuous plant, checked against
  central finite differences of the same ``plant_rhs``;
- closed loop (continuous): the plant interconnected with the rig's controller written as a
  linear system (Ac, Bc, Cc, Dc) from measured outputs to inputs, as the papers analyse it;
- closed loop (sampled): the plant discretized by zero-order hold over the tick (split at the
  computational delay where the rig has one), with the controller's discrete form. The
  finite-difference Jacobian of the simulator's own tick (``tick_jacobian``, run "ideal":
  noise and quantization off) is the test that the two agree.

Poles are in rad/s; a sampled pole z becomes s = ln(z) / T.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import expm

from twin.blocks import zoh
from twin.commands import Settings
from twin.errors import ConflictError
from twin.rig import ControllerModel, OperatingPoint, Rig

ZERO_POLE_TOLERANCE = 1e-8
"""Sampled poles with |z| below this fraction of the largest |z| are the exact one-tick memory
of the controller (z = 0): they have no finite s and are left out."""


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


def _pairs(values: np.ndarray) -> list[list[float]]:
    ordered = sorted(np.asarray(values, dtype=complex), key=lambda v: (v.real, v.imag))
    return [[float(v.real), float(v.imag)] for v in ordered]


def continuous_closed_loop(a: np.ndarray, b: np.ndarray, controller: ControllerModel) -> np.ndarray:
    """State matrix of x' = A x + B u with the continuous controller, states [x, xc]."""
    m = controller.measured
    return np.block([
        [a + b @ controller.d @ m, b @ controller.c],
        [controller.b @ m, controller.a],
    ])


def sampled_closed_loop(a: np.ndarray, b: np.ndarray, controller: ControllerModel, dt_s: float | None = None) -> np.ndarray:
    """One-period transition matrix of the sampled loop, states [x, xc] (and the held output
    u[k-1] where the controller has a computational delay): the plant is held at u[k-1] from
    the sample to ``delay_s``, then at u[k] to the end of the period.

    A continuous controller (``dt_s`` None: one that the twin integrates with the plant inside
    its ticks, as LAMSTF's analog lead networks) has as its transition over a tick of ``dt_s``
    the matrix exponential of the continuous loop."""
    if controller.dt_s is None:
        if dt_s is None:
            raise ValueError("a continuous controller needs the tick dt_s")
        return expm(continuous_closed_loop(a, b, controller) * dt_s)
    dt, delay = controller.dt_s, controller.delay_s
    nc, m_in = controller.order, b.shape[1]
    m = controller.measured
    u_of_x, u_of_xc = controller.d @ m, controller.c  # u[k] = D M x + C xc
    if delay <= 0.0:
        phi, gamma = zoh(a, b, dt)
        return np.block([
            [phi + gamma @ u_of_x, gamma @ u_of_xc],
            [controller.b @ m, controller.a],
        ])
    phi_1, gamma_1 = zoh(a, b, delay)  # [kT, kT + delay): the previous output still held
    phi_2, gamma_2 = zoh(a, b, dt - delay)  # [kT + delay, (k+1)T): the new output
    phi = phi_2 @ phi_1
    return np.block([
        [phi + gamma_2 @ u_of_x, gamma_2 @ u_of_xc, phi_2 @ gamma_1],
        [controller.b @ m, controller.a, np.zeros((nc, m_in))],
        [u_of_x, u_of_xc, np.zeros((m_in, m_in))],
    ])


def sampled_poles(transition: np.ndarray, dt_s: float) -> np.ndarray:
    """Poles s = ln(z) / T of a one-period transition matrix, the exact z = 0 ones left out."""
    z = np.linalg.eigvals(transition) if transition.size else np.zeros(0)
    if not len(z):
        return z.astype(complex)
    z = z[np.abs(z) > ZERO_POLE_TOLERANCE * max(1.0, float(np.max(np.abs(z))))]
    return np.log(z.astype(complex)) / dt_s


@dataclass(frozen=True)
class Linearization:
    """The rig linearized at its operating point (SI units, rad/s).

    Attributes:
        state_names, input_names: labels of the rows/columns of A and B.
        x0, u0: operating point.
        a, b: analytic plant Jacobians.
        a_fd, b_fd: the same by finite differences.
        controller: the continuous controller model (the paper's).
        sampled: the controller as the twin samples it.
        dt_s: controller period, s.
        residual: |plant_rhs| at the operating point (SI units per second), largest entry.
    """

    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    x0: np.ndarray
    u0: np.ndarray
    a: np.ndarray
    b: np.ndarray
    a_fd: np.ndarray
    b_fd: np.ndarray
    controller: ControllerModel
    sampled: ControllerModel
    dt_s: float
    residual: float

    @property
    def k(self) -> np.ndarray:
        """The controller's static gain on the plant state, du = K dx (static controllers only)."""
        if self.controller.order:
            raise ValueError("the controller has dynamics: no static gain")
        return self.controller.d @ self.controller.measured

    @property
    def open_loop_poles(self) -> np.ndarray:
        return np.linalg.eigvals(self.a)

    @property
    def closed_loop_matrix(self) -> np.ndarray:
        return continuous_closed_loop(self.a, self.b, self.controller)

    @property
    def closed_loop_poles(self) -> np.ndarray:
        return np.linalg.eigvals(self.closed_loop_matrix)

    @property
    def sampled_closed_loop_matrix(self) -> np.ndarray:
        return sampled_closed_loop(self.a, self.b, self.sampled, self.dt_s)

    @property
    def sampled_closed_loop_poles(self) -> np.ndarray:
        return sampled_poles(self.sampled_closed_loop_matrix, self.dt_s)

    @property
    def jacobian_error(self) -> float:
        """Largest |analytic - finite difference| over A and B, relative to the largest entry."""
        scale = max(np.abs(self.a).max(), np.abs(self.b).max(), 1e-300)
        return float(max(np.abs(self.a - self.a_fd).max(), np.abs(self.b - self.b_fd).max()) / scale)


def checked_operating_point(rig: Rig, settings: Settings) -> OperatingPoint:
    """The rig's operating point, refused unless it is an equilibrium inside the rig's limits.

    Raises:
        ConflictError: field ``operating_point``, naming the residual or the limit.
    """
    point = rig.operating_point(settings)
    violations = rig.operating_limits(point, settings)  # first: inside a magnet, no residual means anything
    if violations:
        raise ConflictError("operating_point", "outside the rig's limits: " + "; ".join(violations))
    residual = np.abs(rig.plant_rhs(point.state, point.inputs, settings))
    worst = int(np.argmax(residual))
    if not np.all(np.isfinite(residual)) or residual[worst] > rig.equilibrium_tolerance:
        raise ConflictError(
            "operating_point",
            f"not an equilibrium: the plant's d{rig.plant_state_names[worst]}/dt is {residual[worst]:.3g} "
            f"(SI units/s) there, above the tolerance {rig.equilibrium_tolerance:g}",
        )
    return point


def linearize(rig: Rig, settings: Settings) -> Linearization:
    """Linearize ``rig`` under ``settings`` (its current mode, gains, setpoints, params).

    Raises:
        ConflictError: no physical operating point (see ``checked_operating_point``).
    """
    point = checked_operating_point(rig, settings)
    plant_ix, _ = rig.analysis_indices(settings)
    x0, u0 = point.state, point.inputs
    a_full, b_full = rig.plant_jacobian(x0, u0, settings)
    a_fd_full = finite_difference_jacobian(lambda x: rig.plant_rhs(x, u0, settings), x0)
    b_fd_full = finite_difference_jacobian(lambda u: rig.plant_rhs(x0, u, settings), u0)
    sub = np.ix_(plant_ix, plant_ix)
    return Linearization(
        state_names=tuple(rig.plant_state_names[i] for i in plant_ix),
        input_names=rig.input_names,
        x0=x0[plant_ix],
        u0=u0,
        a=a_full[sub],
        b=b_full[plant_ix, :],
        a_fd=a_fd_full[sub],
        b_fd=b_fd_full[plant_ix, :],
        controller=rig.controller_model(settings, point),
        sampled=rig.sampled_controller(settings, point),
        dt_s=rig.info.dt_s,
        residual=float(np.max(np.abs(rig.plant_rhs(x0, u0, settings)))),
    )


def tick_jacobian(rig: Rig, settings: Settings, rel_step: float = 1e-7) -> np.ndarray:
    """Finite-difference Jacobian of one ideal controller tick of the simulator itself, over the
    full-state entries of ``rig.analysis_indices`` (plant and controller memory): the test
    that ``sampled_closed_loop`` describes what the twin really runs."""
    point = checked_operating_point(rig, settings)
    _, full_ix = rig.analysis_indices(settings)
    base = rig.steady_state(point, settings)
    no_disturbance = np.zeros(len(rig.info.disturbances))
    unused_rng = np.random.default_rng(0)

    def tick(values: np.ndarray) -> np.ndarray:
        state = base.copy()
        state[full_ix] = values
        after, _ = rig.advance(state, settings, no_disturbance, 1, unused_rng, ideal=True)
        return after[full_ix]

    return finite_difference_jacobian(tick, base[full_ix], rel_step=rel_step)


def analyze(rig: Rig, settings: Settings) -> dict[str, Any]:
    """The ``analyze --json`` report (DESIGN.md): operating point, gains and poles ([re, im],
    rad/s), plus the sampled loop's poles and the Jacobian check.

    Raises:
        ConflictError: no physical operating point (names the residual or the limit).
    """
    lin = linearize(rig, settings)
    operating_point = dict(zip(lin.state_names, lin.x0.tolist()))
    operating_point.update(zip(lin.input_names, lin.u0.tolist()))
    return {
        "rig": rig.info.name,
        "mode": settings.mode,
        "setpoint": dict(settings.setpoint),
        "operating_point": operating_point,
        "equilibrium_residual": lin.residual,
        "gains": dict(settings.gain),
        "controller_order": lin.controller.order,
        "open_loop_poles": _pairs(lin.open_loop_poles),
        "closed_loop_poles": _pairs(lin.closed_loop_poles),
        "sampled_closed_loop_poles": _pairs(lin.sampled_closed_loop_poles),
        "controller_rate_hz": rig.info.tick_rate_hz,
        "computational_delay_s": lin.sampled.delay_s,
        "jacobian_relative_error": lin.jacobian_error,
        **rig.analysis_extras(settings),
    }
