"""The sampled loop with oversampled sensors through an FIR prefilter (the Angstrom Stage: 30
sensor samples per controller period, 100 taps), checked against a brute-force simulation of
the same timing written here independently: at t_k the controller filters the history of the
samples taken before t_k, then during the tick the sensors are sampled at t_k + j T / N
(j = 0..N-1) into the history while the plant runs at the held output."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from twin.analysis import (
    Linearization,
    nonzero_eigenvalues,
    oversampled_closed_loop,
    sampled_closed_loop,
    sampled_poles,
)
from twin.blocks import fir_decimator_taps
from twin.rig import ControllerModel

PERIOD = 1.0 / 744.0


# ------------------------------------------------------------------------------ brute force
def brute_force(a, b, controller: ControllerModel, x0, history0, xc0, ticks):
    """States [x, history (newest first), xc] at the start of ticks 1..``ticks``, simulated
    sample by sample: the plant advanced by the exact exponential of [[A, B], [0, 0]] over h."""
    n, n_in = a.shape[0], b.shape[1]
    n_over, taps = controller.oversample, controller.taps
    ny = controller.measured.shape[0]
    h = controller.dt_s / n_over
    step = expm(np.block([[a, b], [np.zeros((n_in, n + n_in))]]) * h)
    phi, gamma = step[:n, :n], step[:n, n:]
    x, xc = np.array(x0, float), np.array(xc0, float)
    history = [np.array(history0[i * ny:(i + 1) * ny], float) for i in range(len(taps))]  # newest first
    out = []
    for _ in range(ticks):
        yf = sum(taps[m] * history[m] for m in range(len(taps)))
        u = controller.c @ xc + controller.d @ yf
        xc = controller.a @ xc + controller.b @ yf
        for _ in range(n_over):
            history = [controller.measured @ x] + history[:-1]
            x = phi @ x + gamma @ u
        out.append(np.concatenate([x, *history, xc]))
    return out


def lagged_integrator(lag_rad_s=3000.0):
    """A mass whose velocity follows the command through a stiff first-order lag:
    p' = v, v' = lag (u - v)."""
    return np.array([[0.0, 1.0], [0.0, -lag_rad_s]]), np.array([[0.0], [lag_rad_s]])


def unstable_axis(omega_rad_s=2 * np.pi * 15):
    """A maglev axis, z'' = omega^2 z + u (a negative stiffness)."""
    return np.array([[0.0, 1.0], [omega_rad_s**2, 0.0]]), np.array([[0.0], [1.0]])


def pi_on_position(kp, ki, n_over, taps):
    """xc[k+1] = xc[k] + T yf[k], u = -kp yf - ki xc; y = position."""
    return ControllerModel(
        np.eye(1), np.array([[PERIOD]]), np.array([[-ki]]), np.array([[-kp]]), np.array([[1.0, 0.0]]),
        PERIOD, oversample=n_over, prefilter=taps,
    )


def pid_on_state(kp, kd, ki, n_over, taps):
    """Both states measured (ny = 2): u = -kp z - kd v - ki xc, xc[k+1] = xc[k] + T z."""
    return ControllerModel(
        np.eye(1), np.array([[PERIOD, 0.0]]), np.array([[-ki]]), np.array([[-kp, -kd]]), np.eye(2),
        PERIOD, oversample=n_over, prefilter=taps,
    )


def p_on_position(kp, n_over, taps):
    """u = -kp yf; y = position."""
    return ControllerModel.static(np.array([[-kp]]), np.array([[1.0, 0.0]]), PERIOD, oversample=n_over, prefilter=taps)


def spectral_radius(transition):
    z = nonzero_eigenvalues(transition)
    return float(np.max(np.abs(z))) if len(z) else 0.0


CASES = {
    # name: (plant, controller); 100 taps over N = 30 reach back 4 ticks, 7 taps over N = 12
    # keep only the newest 7 of a tick's 12 samples, one tap at N = 5 is plain decimation.
    "lag-pi-N30-L100": (lagged_integrator(), pi_on_position(300.0, 3000.0, 30, fir_decimator_taps(100, 30))),
    "lag-pi-N12-L7": (lagged_integrator(), pi_on_position(300.0, 3000.0, 12, fir_decimator_taps(7, 12))),
    "lag-pi-N5-unfiltered": (lagged_integrator(), pi_on_position(300.0, 3000.0, 5, None)),
    "unstable-pid-N30-L100": (unstable_axis(), pid_on_state(2.2e4, 180.0, 1e5, 30, fir_decimator_taps(100, 30))),
    "unstable-pid-N8-L20": (unstable_axis(), pid_on_state(2.2e4, 180.0, 1e5, 8, fir_decimator_taps(20, 8))),
    "lag-pi-N1-L9": (lagged_integrator(), pi_on_position(300.0, 3000.0, 1, fir_decimator_taps(9, 2))),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_transition_is_the_brute_force_loop_tick_by_tick(case):
    (a, b), controller = CASES[case]
    ny, n_taps = controller.measured.shape[0], len(controller.taps)
    transition = sampled_closed_loop(a, b, controller)
    assert transition.shape == (2 + n_taps * ny + 1,) * 2
    rng = np.random.default_rng(len(case))
    x0, history0, xc0 = rng.standard_normal(2), rng.standard_normal(n_taps * ny), rng.standard_normal(1)
    state = np.concatenate([x0, history0, xc0])
    for k, expected in enumerate(brute_force(a, b, controller, x0, history0, xc0, 12), start=1):
        state = transition @ state
        error = np.linalg.norm(state - expected) / np.linalg.norm(expected)
        assert error < 1e-12, (k, error)


@pytest.mark.parametrize(("n_taps", "factor"), [(100, 30), (7, 12), (20, 8), (9, 2), (101, 3)])
def test_the_decimator_taps_are_scipys_firwin_bit_for_bit(n_taps, factor):
    """``fir_decimator_taps`` computes what ``scipy.signal.firwin`` gives (Hamming window, unit DC
    gain) without importing scipy.signal: the Angstrom's filter, and so its runs, are unchanged."""
    from scipy import signal

    expected = signal.firwin(n_taps, 0.8 / factor)
    assert np.array_equal(fir_decimator_taps(n_taps, factor), expected / expected.sum())


def test_each_block_of_the_transition_is_where_the_convention_puts_it():
    """One tick from a single nonzero entry of the history: the FIR reads it at t_k (u_k and
    xc_{k+1}), and the sample itself moves N blocks down, or drops out past the last tap."""
    (a, b) = lagged_integrator()
    taps = fir_decimator_taps(10, 4)
    controller = pi_on_position(300.0, 3000.0, 4, taps)
    transition = oversampled_closed_loop(a, b, controller)
    for block in range(10):
        column = transition[:, 2 + block]
        assert column[-1] == pytest.approx(PERIOD * taps[block])  # xc += T yf
        history = column[2:12]
        if block + 4 < 10:
            assert history[block + 4] == 1.0
        assert np.all(history[4:][np.arange(6) != block] == 0.0)  # no other old sample moves
    assert np.all(transition[2 + 4:12, 0:2] == 0.0)  # old samples do not see this tick's plant
    assert np.allclose(transition[2:6, 0], 1.0)  # y = position, sampled at t_k + j h: p carries over
    assert transition[2 + 3, 1] == 0.0 and transition[2 + 0, 1] > transition[2 + 2, 1] > 0.0  # newest first


# --------------------------------------------------------------------- N = 1: one tick of latency
def delay_register_controller(controller: ControllerModel) -> ControllerModel:
    """The same controller behind an L-deep shift register of its input, as an ordinary
    (not oversampled) discrete controller: states [register (newest first), xc]."""
    taps = controller.taps
    ny, nc, n_taps = controller.measured.shape[0], controller.order, len(taps)
    depth = n_taps * ny
    fir = np.kron(taps[None, :], np.eye(ny))
    shift = np.eye(depth, k=-ny)  # block i <- block i - 1
    a = np.block([[shift, np.zeros((depth, nc))], [controller.b @ fir, controller.a]])
    b = np.vstack([np.eye(depth, ny), np.zeros((nc, ny))])
    c = np.hstack([controller.d @ fir, controller.c])
    return ControllerModel(a, b, c, np.zeros_like(controller.d), controller.measured, controller.dt_s)


@pytest.mark.parametrize("taps", [np.ones(1), fir_decimator_taps(9, 2)], ids=["one-tap", "nine-taps"])
def test_at_one_sample_per_tick_the_history_is_a_delay_register_before_the_controller(taps):
    a, b = unstable_axis()
    oversampled = pid_on_state(2.2e4, 180.0, 1e5, 1, taps)
    assert oversampled.oversampled
    register = delay_register_controller(oversampled)
    np.testing.assert_allclose(
        sampled_closed_loop(a, b, oversampled), sampled_closed_loop(a, b, register), rtol=0, atol=1e-15
    )


def test_one_sample_one_tap_is_the_prompt_loop_plus_exactly_one_tick_of_latency():
    a, b = unstable_axis()
    prompt = pid_on_state(2.2e4, 180.0, 1e5, 1, None)  # the default sensor chain: y(t_k) used at t_k
    assert not prompt.oversampled
    latent = pid_on_state(2.2e4, 180.0, 1e5, 1, np.ones(1))
    prompt_poles = np.sort_complex(sampled_poles(sampled_closed_loop(a, b, prompt), PERIOD))
    latent_poles = np.sort_complex(sampled_poles(sampled_closed_loop(a, b, latent), PERIOD, deflate=True))
    # [x, y register (ny = 2), xc]: one register direction is exact memory (z = 0), as only
    # nu = 1 combination of it reaches the plant.
    assert len(prompt_poles) == 3 and len(latent_poles) == 4
    # The latency moves the fast poles (the slow integral one hardly): not the prompt loop's
    # poles plus an extra one ...
    moved = np.min(np.abs(prompt_poles[:, None] - latent_poles[None, :]), axis=1)
    assert np.max(moved) > 20.0 and np.min(moved) < 1.0
    # ... and a one-tick delay on the measurement is the same loop as on the output (z^-1
    # commutes): the existing computational-delay path as its delay tends to the whole period.
    nearly = ControllerModel(prompt.a, prompt.b, prompt.c, prompt.d, prompt.measured, PERIOD, PERIOD * (1 - 1e-10))
    delayed_poles = np.sort_complex(sampled_poles(sampled_closed_loop(a, b, nearly), PERIOD))
    assert len(delayed_poles) == 4  # [x, xc, u held]
    np.testing.assert_allclose(latent_poles, delayed_poles, rtol=1e-6)


# ------------------------------------------------------------------------------ gain sweeps
@pytest.mark.parametrize("n_over", [1, 2, 3, 5, 30])
def test_a_decimated_integrator_loses_stability_at_its_closed_form_gain(n_over):
    """x' = u, u = -k y(t_k - h) (plain decimation: the last sample before t_k). With a = k T,
    x[k+1] = x[k] - a ((1 - 1/N) x[k] + x[k-1] / N): z^2 - (1 - a (N-1)/N) z + a / N, stable
    (Jury) for a < 1 at N = 1, else a < min(N, 2N / (N - 2))."""
    critical = 1.0 if n_over == 1 else min(n_over, 2 * n_over / (n_over - 2)) if n_over > 2 else n_over
    a, b, measured = np.zeros((1, 1)), np.ones((1, 1)), np.ones((1, 1))
    for factor, stable in ((0.97, True), (1.03, False)):
        gain = factor * critical / PERIOD
        controller = ControllerModel.static(-gain * np.ones((1, 1)), measured, PERIOD, oversample=n_over, prefilter=np.ones(1))
        radius = spectral_radius(sampled_closed_loop(a, b, controller))
        assert (radius < 1.0) == stable, (factor, radius)


def test_a_gain_sweep_agrees_with_the_brute_force_and_the_filter_costs_gain_margin():
    a, b = lagged_integrator()
    n_over = 30
    filtered_taps = fir_decimator_taps(100, n_over)
    rng = np.random.default_rng(7)
    x0 = rng.standard_normal(2)
    gains = np.geomspace(30.0, 3000.0, 9)
    critical = {}
    for name, taps in (("filtered", filtered_taps), ("decimated", np.ones(1))):
        radii = []
        for gain in gains:
            controller = p_on_position(gain, n_over, taps)
            radius = spectral_radius(sampled_closed_loop(a, b, controller))
            radii.append(radius)
            if abs(radius - 1.0) > 0.02:  # the simulated growth over 300 ticks says the same
                history0 = np.tile(controller.measured @ x0, len(taps))
                last = brute_force(a, b, controller, x0, history0, np.zeros(0), 300)[-1]
                assert (np.linalg.norm(last) < np.linalg.norm(x0)) == (radius < 1.0), (name, gain, radius)
        stable = np.array(radii) < 1.0
        assert stable[0] and not stable[-1]
        boundary = int(np.argmin(stable))  # the first unstable gain ...
        assert np.all(stable[:boundary]) and not np.any(stable[boundary:])  # ... and one crossing
        critical[name] = gains[boundary]
    assert critical["filtered"] < critical["decimated"]  # the FIR's group delay is phase lag


# ------------------------------------------------------------------------ the Angstrom size
def angstrom_sized_loop():
    """Six decoupled unstable axes (12 states), six sensors at 30 x 744 Hz through 100 taps,
    a discrete PD per axis with a two-state filter (12 controller states): 624 x 624."""
    omega = 2 * np.pi * 15
    a, b = np.zeros((12, 12)), np.zeros((12, 6))
    a[:6, 6:], a[6:, :6], b[6:] = np.eye(6), omega**2 * np.eye(6), np.eye(6)
    measured = np.hstack([np.eye(6), np.zeros((6, 6))])
    wc, zeta = 2 * np.pi * 12, 0.7  # at 20 Hz the filter's 1.65 ticks and the tick of latency destabilize it
    kp, kd = wc**2 + omega**2, 2 * zeta * wc
    alpha = 0.5  # xc = [previous yf, filtered difference]
    ac = np.kron(np.array([[0.0, 0.0], [-alpha / PERIOD, 1 - alpha]]), np.eye(6))
    bc = np.kron(np.array([[1.0], [alpha / PERIOD]]), np.eye(6))
    cc = np.kron(np.array([[0.0, -kd]]), np.eye(6))
    controller = ControllerModel(ac, bc, cc, -kp * np.eye(6), measured, PERIOD, oversample=30, prefilter=fir_decimator_taps(100, 30))
    return a, b, controller


def test_the_angstrom_sized_transition_has_its_poles_deflated_exactly():
    a, b, controller = angstrom_sized_loop()
    transition = sampled_closed_loop(a, b, controller)  # how fast: tests/bench/bench_angstrom.py
    assert transition.shape == (624, 624)
    plain = np.linalg.eigvals(transition)
    deflated = nonzero_eigenvalues(transition)
    # The history's exact zeros lie in Jordan blocks a few ticks long: eigvals spreads them far
    # above ZERO_POLE_TOLERANCE, so plain filtering by |z| would report hundreds of "poles".
    assert np.count_nonzero(np.abs(plain) > 1e-8) > 10 * len(deflated)
    assert 0 < len(deflated) < 100 and len(deflated) % 6 == 0  # six identical axes
    axis = [0, 6]  # the first axis: z and v; its controller states [previous yf, difference]
    single_controller = ControllerModel(
        controller.a[np.ix_(axis, axis)], controller.b[axis][:, :1], controller.c[:1][:, axis], controller.d[:1, :1],
        controller.measured[:1][:, axis], PERIOD, oversample=30, prefilter=controller.taps,
    )
    single_transition = oversampled_closed_loop(a[np.ix_(axis, axis)], b[axis][:, :1], single_controller)
    assert single_transition.shape == (104, 104)
    single = nonzero_eigenvalues(single_transition)
    assert len(deflated) == 6 * len(single)
    scale = np.linalg.norm(single_transition, 2)
    for z in single:  # each axis's poles, six times over, and each an eigenvalue
        assert np.count_nonzero(np.abs(deflated - z) < 1e-8) == 6
        assert np.linalg.svd(single_transition - z * np.eye(104), compute_uv=False)[-1] < 1e-12 * scale
    for z in plain[np.abs(plain) > 1e-2]:  # every one plain eigvals resolves is among them
        assert np.min(np.abs(deflated - z)) < 1e-9
    poles = sampled_poles(transition, PERIOD, deflate=True)
    assert len(poles) == len(deflated) and max(poles.real) < 0  # the PD holds every axis


def test_a_linearization_reports_the_deflated_poles_of_an_oversampled_controller():
    a, b, controller = angstrom_sized_loop()
    continuous = ControllerModel.static(controller.d, controller.measured)
    lin = Linearization(
        state_names=tuple(f"x{i}" for i in range(12)), input_names=tuple(f"u{i}" for i in range(6)),
        x0=np.zeros(12), u0=np.zeros(6), a=a, b=b, a_fd=a, b_fd=b,
        controller=continuous, sampled=controller, dt_s=PERIOD, residual=0.0,
    )
    assert lin.sampled_closed_loop_matrix.shape == (624, 624)
    np.testing.assert_allclose(
        np.sort_complex(lin.sampled_closed_loop_poles),
        np.sort_complex(sampled_poles(lin.sampled_closed_loop_matrix, PERIOD, deflate=True)),
    )
    assert len(lin.sampled_closed_loop_poles) < 100


# ------------------------------------------------------------------------------- the model
def test_the_defaults_keep_the_plain_sampled_loop():
    a, b = unstable_axis()
    plain = ControllerModel.static(np.array([[-2.2e4, -180.0]]), np.eye(2), PERIOD)
    assert plain.oversample == 1 and plain.prefilter is None and not plain.oversampled
    assert sampled_closed_loop(a, b, plain).shape == (2, 2)
    np.testing.assert_array_equal(plain.taps, [1.0])


def test_discretized_takes_the_sensor_chain_and_the_model_checks_it():
    a, b = np.array([[-5.0]]), np.array([[1.0, 0.0]])
    continuous = ControllerModel(a, b, np.array([[2.0]]), np.array([[1.0, 0.5]]), np.eye(2))
    taps = [0.5, 0.3, 0.2]
    digital = continuous.discretized(PERIOD, oversample=30, prefilter=taps)
    assert digital.oversample == 30 and digital.prefilter.tolist() == taps and digital.dt_s == PERIOD
    assert not digital.prefilter.flags.writeable
    assert continuous.discretized(PERIOD).oversampled is False
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(ValueError, match="oversample"):
            ControllerModel.static(np.ones((1, 1)), np.ones((1, 1)), PERIOD, oversample=bad)
    for bad in (np.ones((2, 2)), [], [1.0, np.nan]):
        with pytest.raises(ValueError, match="prefilter"):
            ControllerModel.static(np.ones((1, 1)), np.ones((1, 1)), PERIOD, prefilter=bad)
    with pytest.raises(ValueError, match="discrete"):
        ControllerModel.static(np.ones((1, 1)), np.ones((1, 1)), prefilter=[1.0])
    with pytest.raises(ValueError, match="discrete"):
        ControllerModel.static(np.ones((1, 1)), np.ones((1, 1)), oversample=4)
    with pytest.raises(NotImplementedError):
        continuous.discretized(PERIOD, 0.2 * PERIOD, prefilter=taps)
    delayed = continuous.discretized(PERIOD, 0.2 * PERIOD)  # a delay alone is as before
    assert delayed.delay_s == 0.2 * PERIOD and not delayed.oversampled
    assert sampled_closed_loop(np.zeros((1, 1)), np.ones((1, 1)), ControllerModel.static(
        np.ones((1, 1)), np.ones((1, 1)), PERIOD, 0.2 * PERIOD)).shape == (2, 2)  # [x, u held]


def test_the_kernel_fir_blocks_are_a_decimating_convolution():
    """``fir_push`` / ``fir_output`` (the shift register the Angstrom kernel runs): pushing a
    period of N samples and reading once equals np.convolve's output at every N-th sample."""
    from twin.blocks import fir_decimator_taps, fir_output, fir_push

    taps = fir_decimator_taps(100, 30)
    signal = np.random.default_rng(4).standard_normal(30 * 20)
    history = np.zeros(100)
    outputs = []
    for k in range(20):
        fir_push(history, signal[30 * k:30 * (k + 1)])
        outputs.append(fir_output(history, taps))
    full = np.convolve(signal, taps)[: len(signal)]
    assert np.allclose(outputs, full[29::30], rtol=1e-12, atol=1e-14)
