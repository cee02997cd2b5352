"""The structural sampled loop with a computational delay (LAMSTF: 0.43 ms of a 1 ms period),
checked against a brute-force simulation of the same digital loop with a fine integration."""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from twin.analysis import sampled_closed_loop, sampled_poles
from twin.blocks import lead_network
from twin.rig import ControllerModel


def brute_force(a, b, controller: ControllerModel, x0, periods, substeps=430):
    """Plant integrated exactly on a fine grid; the controller samples at kT and its output is
    applied at kT + delay, held until the next output."""
    dt, delay = controller.dt_s, controller.delay_s
    h = dt / 1000.0
    step = expm(np.block([[a, b], [np.zeros((b.shape[1], a.shape[0] + b.shape[1]))]]) * h)
    phi, gamma = step[: a.shape[0], : a.shape[0]], step[: a.shape[0], a.shape[0]:]
    x, xc, held = x0.copy(), np.zeros(controller.order), np.zeros(b.shape[1])
    switch = round(delay / h)
    for _ in range(periods):
        y = controller.measured @ x
        u = controller.c @ xc + controller.d @ y
        xc = controller.a @ xc + controller.b @ y
        for i in range(1000):
            if i == switch:
                held = u
            x = phi @ x + gamma @ held
    return x, xc, held


def test_a_delayed_lead_network_loop_matches_brute_force():
    # An unstable axis like LAMSTF's compass-needle mode: theta'' = 3455 theta + u / I (1/s^2).
    inertia = 5.508e-6
    a = np.array([[0.0, 1.0], [58.7793**2, 0.0]])
    b = np.array([[0.0], [1.0 / inertia]])
    omega, zeta = 75.0, 0.707
    p = omega**2 * inertia + 58.7793**2 * inertia  # eq. (30) with K B_x = -I * 58.78^2
    r = 2 * zeta * omega * inertia
    ac, bc, cc, dc = lead_network(np.array([p]), np.array([r]), 750.0)
    continuous = ControllerModel(ac, bc, -cc, -dc, np.array([[1.0, 0.0]]))  # u = -G(s) theta
    digital = continuous.discretized(1e-3, delay_s=0.43e-3)
    transition = sampled_closed_loop(a, b, digital)
    assert transition.shape == (4, 4)  # plant 2, lead state 1, held output 1
    x0 = np.array([1e-3, 0.0])
    state = np.concatenate([x0, np.zeros(1), np.zeros(1)])
    for _ in range(20):
        state = transition @ state
    x, xc, held = brute_force(a, b, digital, x0, 20)
    np.testing.assert_allclose(state, np.concatenate([x, xc, held]), rtol=1e-6, atol=1e-12)
    assert max(s.real for s in sampled_poles(transition, 1e-3)) < 0


def test_a_vanishing_delay_gives_the_plain_zoh_loop():
    a = np.array([[0.0, 1.0], [100.0, 0.0]])
    b = np.array([[0.0], [1.0]])
    prompt = ControllerModel.static(np.array([[-400.0, -30.0]]), np.eye(2), 1e-3, 0.0)
    tiny = ControllerModel.static(np.array([[-400.0, -30.0]]), np.eye(2), 1e-3, 1e-12)
    plain = np.sort_complex(sampled_poles(sampled_closed_loop(a, b, prompt), 1e-3))
    almost = np.sort_complex(sampled_poles(sampled_closed_loop(a, b, tiny), 1e-3))
    assert len(plain) == 2 and len(almost) == 2  # the held output's z ~ 0 is the exact memory
    np.testing.assert_allclose(almost, plain, rtol=1e-6)
