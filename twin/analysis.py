"""Linear analysis of a rig at its operating point, from the twin's own plant and controller.

- operating point: the rig's equilibrium, checked: the plant's residual there (a point that is
  not an equilibrium is refused) and the rig's physical limits (amplifier range, pole face,
  sensor windows, stops: a point outside them is refused, naming the limit);
- open loop: the analytic Jacobian (A, B) of the rig's continuous plant, checked against
  central finite differences of the same ``plant_rhs``;
- closed loop (continuous): the plant interconnected with the rig's controller written as a
  linear system (Ac, Bc, Cc, Dc) from measured outputs to inputs, as the papers analyse it;
- closed loop (sampled): the plant discretized by zero-order hold over the tick (split at the
  computational delay where the rig has one), with the controller's discrete form; where the
  sensors are oversampled through an FIR prefilter, over each sensor sample, with the sensor
  history in the state (``oversampled_closed_loop``). The
  finite-difference Jacobian of the simulator's own tick (``tick_jacobian``, run "ideal":
  noise and quantization off) is the test that the two agree.

Poles are in rad/s; a sampled pole z becomes s = ln(z) / T.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import expm, matrix_balance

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


def complex_step_jacobian(rhs: Callable[[np.ndarray, np.ndarray], np.ndarray], x: np.ndarray, u: np.ndarray,
                          h: float = 1e-30) -> tuple[np.ndarray, np.ndarray]:
    """(d rhs/dx, d rhs/du) exact to rounding: Im rhs(x + i h e_k, u) / h (Squire & Trapp 1998),
    for a right-hand side written so that it also runs on complex numbers. No subtraction loses
    digits, unlike finite differences: a rig's analytic ``plant_jacobian`` by construction."""
    x, u = np.asarray(x, float), np.asarray(u, float)
    a = np.column_stack([np.asarray(rhs(x + 1j * h * e, u.astype(complex))).imag / h for e in np.eye(len(x))])
    b = np.column_stack([np.asarray(rhs(x.astype(complex), u + 1j * h * e)).imag / h for e in np.eye(len(u))])
    return a, b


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
    the matrix exponential of the continuous loop.

    An oversampled controller (``controller.oversampled``: N = ``oversample`` > 1 or a
    ``prefilter``) gets ``oversampled_closed_loop``: states [x, sensor history, xc]."""
    if controller.dt_s is None:
        if dt_s is None:
            raise ValueError("a continuous controller needs the tick dt_s")
        return expm(continuous_closed_loop(a, b, controller) * dt_s)
    if controller.oversampled:
        return oversampled_closed_loop(a, b, controller)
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


def oversampled_closed_loop(a: np.ndarray, b: np.ndarray, controller: ControllerModel) -> np.ndarray:
    """One-period transition matrix of a loop whose sensors are sampled N times per controller
    period through an FIR prefilter (taps[0] on the newest sample; L taps; ny measured channels).

    Timing: tick k spans [t_k, t_k + T), T = ``controller.dt_s``, h = T / N.

    - At t_k the controller computes u_k = C xc_k + D yf_k and xc_{k+1} = A xc_k + B yf_k, with
      yf_k = sum_{m<L} taps[m] y_{newest-m} over the history as it stands at t_k: the L newest
      sensor samples taken before t_k (one period of latency). u_k is held over the whole tick.
    - For j = 0..N-1: the sample y = measured @ x(t_k + j h) is pushed into the history (the
      sample at t_k is the first of this tick), then the plant advances over h with u_k by zero-
      order hold, x <- Phi_h x + Gamma_h u_k (``twin.blocks.zoh(a, b, h)``).

    States [x (n), history (L blocks of ny, newest first), xc (nc)]: at t_k block 0 holds
    y(t_k - h), block i holds y(t_k - (i + 1) h). With N = 1 and taps [1.0] this is the plain
    sampled loop with a one-tick delay register in front of the controller.

    Raises:
        NotImplementedError: with ``delay_s`` > 0 (not modelled inside the oversampled period).
    """
    if controller.delay_s > 0.0:
        raise NotImplementedError("oversampled sensors with a computational delay (delay_s > 0)")
    period = float(controller.dt_s)
    n_over, taps = controller.oversample, controller.taps
    measured = controller.measured
    n, n_in = a.shape[0], b.shape[1]
    ny, n_taps, nc = measured.shape[0], len(taps), controller.order
    hist = n_taps * ny
    phi_h, gamma_h = zoh(a, b, period / n_over)
    # x(t_k + j h) = P[j] x_k + G[j] u_k, j = 0..N
    powers, gains = np.empty((n_over + 1, n, n)), np.empty((n_over + 1, n, n_in))
    powers[0], gains[0] = np.eye(n), 0.0
    for j in range(n_over):
        powers[j + 1] = phi_h @ powers[j]
        gains[j + 1] = phi_h @ gains[j] + gamma_h
    # u_k = C xc_k + D F h_k with F = [taps[0] I, taps[1] I, ...] (ny x L ny); yf_k = F h_k.
    fir = np.kron(taps[None, :], np.eye(ny))
    u_of_h, u_of_xc = controller.d @ fir, controller.c

    ix_x, ix_h, ix_c = slice(0, n), slice(n, n + hist), slice(n + hist, n + hist + nc)
    t = np.zeros((n + hist + nc, n + hist + nc))
    t[ix_x, ix_x] = powers[n_over]
    t[ix_x, ix_h] = gains[n_over] @ u_of_h
    t[ix_x, ix_c] = gains[n_over] @ u_of_xc
    # This tick's samples land in blocks 0..K-1 (block i: the sample at j = N - 1 - i) ...
    fresh = min(n_over, n_taps)
    j = n_over - 1 - np.arange(fresh)
    sample_of_x = (measured @ powers[j]).reshape(fresh * ny, n)
    sample_of_u = (measured @ gains[j]).reshape(fresh * ny, n_in)
    rows = slice(n, n + fresh * ny)
    t[rows, ix_x] = sample_of_x
    t[rows, ix_h] = sample_of_u @ u_of_h
    t[rows, ix_c] = sample_of_u @ u_of_xc
    # ... and the older ones shift down by N blocks (block i <- block i - N), the rest drop out.
    kept = hist - n_over * ny
    if kept > 0:
        r = np.arange(kept)
        t[n + n_over * ny + r, n + r] = 1.0
    t[ix_c, ix_h] = controller.b @ fir
    t[ix_c, ix_c] = controller.a
    return t


def nonzero_eigenvalues(transition: np.ndarray, rtol: float | None = None) -> np.ndarray:
    """The eigenvalues of ``transition`` with its exact z = 0 ones deflated (staircase: balance,
    then repeatedly split off the numerical null space by an SVD, an orthogonal similarity).

    A sensor history (``oversampled_closed_loop``) gives hundreds of exact zeros in Jordan blocks
    of a few ticks' length; ``np.linalg.eigvals`` spreads a block of size k to |z| ~ eps**(1/k)
    (1e-6 to 1e-3), far above ``ZERO_POLE_TOLERANCE``, and those would read as poles. The null
    space is decided by the singular values: below ``rtol`` (default: size * eps) times the
    largest, step by step. For a matrix known only to ~1e-9 (a finite-difference Jacobian),
    pass an ``rtol`` above its noise, e.g. 1e-7."""
    x = np.asarray(transition, dtype=float)
    if not x.size:
        return np.zeros(0, dtype=complex)
    x, _ = matrix_balance(x, permute=False)  # a diagonal similarity by powers of 2: exact
    while x.shape[0]:
        _, sv, vh = np.linalg.svd(x)
        tol = (rtol if rtol is not None else x.shape[0] * np.finfo(float).eps) * sv[0]
        rank = int(np.count_nonzero(sv > tol))
        if rank == x.shape[0]:
            break
        keep = vh[:rank].T  # [keep, null]' X [keep, null] = [[keep' X keep, 0], [*, 0]]
        x = keep.T @ x @ keep
    return np.linalg.eigvals(x).astype(complex) if x.size else np.zeros(0, dtype=complex)


def sampled_poles(transition: np.ndarray, dt_s: float, deflate: bool = False) -> np.ndarray:
    """Poles s = ln(z) / T of a one-period transition matrix, the exact z = 0 ones left out.

    ``deflate``: remove the exact zeros structurally first (``nonzero_eigenvalues``), as an
    oversampled loop's sensor history needs; otherwise they are told by |z| alone."""
    z = nonzero_eigenvalues(transition) if deflate else (np.linalg.eigvals(transition) if transition.size else np.zeros(0))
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
        a_fd, b_fd: the same by finite differences (None: not computed, ``linearize(check=False)``).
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
    a_fd: np.ndarray | None
    b_fd: np.ndarray | None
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
        """The sampled loop's poles; an oversampled loop's sensor history deflated exactly."""
        return sampled_poles(self.sampled_closed_loop_matrix, self.dt_s, deflate=self.sampled.oversampled)

    @property
    def jacobian_error(self) -> float:
        """Largest |analytic - finite difference| over A and B, relative to the largest entry
        (NaN: the finite differences were not computed)."""
        if self.a_fd is None or self.b_fd is None:
            return float("nan")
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


def linearize(rig: Rig, settings: Settings, check: bool = True) -> Linearization:
    """Linearize ``rig`` under ``settings`` (its current mode, gains, setpoints, params).
    ``check``: also the finite-difference Jacobians that check the analytic ones (a sweep of
    thousands of points that only wants the poles skips them: they double the cost).

    Raises:
        ConflictError: no physical operating point (see ``checked_operating_point``).
    """
    point = checked_operating_point(rig, settings)
    plant_ix, _ = rig.analysis_indices(settings)
    x0, u0 = point.state, point.inputs
    a_full, b_full = rig.plant_jacobian(x0, u0, settings)
    sub = np.ix_(plant_ix, plant_ix)
    a_fd = finite_difference_jacobian(lambda x: rig.plant_rhs(x, u0, settings), x0)[sub] if check else None
    b_fd = finite_difference_jacobian(lambda u: rig.plant_rhs(x0, u, settings), u0)[plant_ix, :] if check else None
    return Linearization(
        state_names=tuple(rig.plant_state_names[i] for i in plant_ix),
        input_names=rig.input_names,
        x0=x0[plant_ix],
        u0=u0,
        a=a_full[sub],
        b=b_full[plant_ix, :],
        a_fd=a_fd,
        b_fd=b_fd,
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


def linearization_report(rig: Rig, lin: Linearization) -> dict[str, Any]:
    """The open-loop plant of ``lin`` as plain JSON, for a controller designer: x' = A dx + B du,
    dy = C dx about (``x_op``, ``u_op``), over the plant states taking part in the analysis of
    the mode. C is the twin's own controller's ``measured`` (the sampled one: what the rig's
    controller reads at the tick, before any prefilter); the outputs are named by the rig's
    external sensors where there are as many or more (their order leads), else y0, y1, ...
    ``dt_s`` is the tick (the controller period)."""
    c = np.asarray(lin.sampled.measured, dtype=float)
    sensors = tuple(rig.external.sensors) if rig.external is not None else ()
    outputs = list(sensors[: c.shape[0]]) if len(sensors) >= c.shape[0] else [f"y{i}" for i in range(c.shape[0])]
    return {
        "state_names": list(lin.state_names),
        "input_names": list(lin.input_names),
        "output_names": outputs,
        "a": lin.a.tolist(),
        "b": lin.b.tolist(),
        "c": c.tolist(),
        "x_op": lin.x0.tolist(),
        "u_op": lin.u0.tolist(),
        "dt_s": float(rig.info.dt_s),
    }


def analyze(rig: Rig, settings: Settings) -> dict[str, Any]:
    """The ``analyze --json`` report: operating point, gains and poles ([re, im],
    rad/s), plus the sampled loop's poles, the Jacobian check and the open-loop plant itself
    (``linearization``: A, B, C, the operating point and the tick, see ``linearization_report``).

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
        **({"sensor_oversample": lin.sampled.oversample, "prefilter_taps": len(lin.sampled.taps)} if lin.sampled.oversampled else {}),
        "jacobian_relative_error": lin.jacobian_error,
        **rig.analysis_extras(settings),
        "linearization": linearization_report(rig, lin),
    }


def design_stability(rig: Rig, settings: Settings) -> dict[str, Any]:
    """Whether the twin's own controller holds the plant at the settings' operating point, cheap
    enough to answer a command with (about 1 ms for the balls, 10 ms for LAMSTF, 70 ms for the
    Angstrom: the analytic Jacobian only, no finite-difference check).

    The loop analysed is the one the twin runs, sampled at the tick with its delay, except where
    the sensors are oversampled through a prefilter (the Angstrom): its sampled loop has hundreds
    of states and takes seconds, so the continuous loop, as the paper analyses it, stands in
    (``analyze`` gives both). A simulator may run an unstable design; this says so.

    Returns:
        ``{"stable": bool, "largest_real_part_1_s": float, "loop": "sampled" | "continuous",
        "text": ...}``; where there is nothing to analyse (mode external or off, an open-loop
        mode, no equilibrium inside the limits) ``stable`` and the real part are None and
        ``text`` says why.
    """
    try:
        lin = linearize(rig, settings, check=False)
    except ConflictError as error:
        return {"stable": None, "largest_real_part_1_s": None, "loop": None, "text": f"not analysed: {error.message}"}
    loop, poles = ("continuous", lin.closed_loop_poles) if lin.sampled.oversampled else ("sampled", lin.sampled_closed_loop_poles)
    largest = float(np.max(poles.real))
    stable = largest < 0.0
    verdict = "stable" if stable else "UNSTABLE: the design cannot hold the plant"
    return {"stable": stable, "largest_real_part_1_s": largest, "loop": loop,
            "text": f"{verdict} (largest real part of the {loop} closed loop's poles {largest:+.4g} 1/s)"}
