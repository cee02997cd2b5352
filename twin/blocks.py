"""Discrete building blocks shared by the rigs' tick kernels and their analysis.

The ``@njit`` functions run inside tick kernels; the design functions (plain Python, scipy)
turn a rig's settings into the coefficients those kernels use, once per change of settings.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy.linalg import expm


# ------------------------------------------------------------------------------ kernel blocks
@njit(cache=True, nogil=True)
def saturate(value: float, lower: float, upper: float) -> float:
    """``value`` clamped to [lower, upper]."""
    return min(max(value, lower), upper)


@njit(cache=True, nogil=True)
def lowpass_step(output: float, target: float, alpha: float) -> float:
    """One step of a first-order low-pass: y += alpha (x - y) (``lowpass_alpha`` gives alpha)."""
    return output + alpha * (target - output)


@njit(cache=True, nogil=True)
def quantize(value: float, lsb: float, lower: float, upper: float) -> float:
    """An ADC or DAC: clamp to its range, then round to the nearest code (lsb: one code's
    width, in the value's unit; lsb <= 0 leaves the value exact, as in the ideal analysis)."""
    clamped = min(max(value, lower), upper)
    if lsb <= 0.0:
        return clamped
    return lower + round((clamped - lower) / lsb) * lsb


@njit(cache=True, nogil=True)
def raise_flag(bits: float, bit: int) -> float:
    """``bits`` (a fault or alarm word held as float64) with ``bit`` set."""
    return float(int(bits) | bit)


@njit(cache=True, nogil=True)
def has_flag(bits: float, bit: int) -> bool:
    return (int(bits) & bit) != 0


@njit(cache=True, nogil=True)
def fir_push(history: np.ndarray, samples: np.ndarray) -> None:
    """Push one decimation period's ``samples`` (oldest first) into a FIR's ``history`` (newest
    first, len(taps) long), in place: a shift register, so that each entry keeps its meaning from
    period to period (the analysis takes the history as states: ``ControllerModel.prefilter``)."""
    n, m = len(history), len(samples)
    for k in range(n - 1, m - 1, -1):
        history[k] = history[k - m]
    for j in range(min(m, n)):
        history[j] = samples[m - 1 - j]


@njit(cache=True, nogil=True)
def fir_output(history: np.ndarray, taps: np.ndarray) -> float:
    """The FIR's output over ``history`` (newest first; ``taps[0]`` weighs the newest sample).
    Called once per decimation period, it is a polyphase decimator: len(taps) multiply-adds per
    output kept instead of per input sample."""
    acc = 0.0
    for k in range(len(taps)):
        acc += taps[k] * history[k]
    return acc


# ------------------------------------------------------------------------------ design helpers
def lowpass_alpha(cutoff_hz: float, dt_s: float) -> float:
    """Coefficient of ``lowpass_step`` for a first-order low-pass at ``cutoff_hz`` sampled at dt_s
    (backward Euler of tau y' = x - y)."""
    tau = 1.0 / (2.0 * math.pi * cutoff_hz)
    return dt_s / (tau + dt_s)


def fir_decimator_taps(n_taps: int, factor: int, cutoff_fraction: float = 0.8) -> np.ndarray:
    """Low-pass taps (unit DC gain) for decimation by ``factor``: cut-off at ``cutoff_fraction``
    of the output Nyquist frequency, Hamming window. Computed as ``scipy.signal.firwin`` computes
    them, bit for bit (tests/test_oversampled_loop.py checks), without importing scipy.signal: 0.7 s (2 s
    loaded) of every process that builds the Angstrom's catalog (serve, its workers, the CLI)."""
    cutoff = cutoff_fraction / factor  # of the input Nyquist frequency
    m = np.arange(0, n_taps) - 0.5 * (n_taps - 1)
    taps = cutoff * np.sinc(cutoff * m)
    window = np.zeros(n_taps)  # symmetric Hamming as scipy's general_cosine sums it
    angle = np.linspace(-np.pi, np.pi, n_taps)
    for k, weight in enumerate((0.54, 1.0 - 0.54)):
        window += weight * np.cos(k * angle)
    taps = taps * window
    taps = taps / taps.sum()  # firwin's scaling
    return taps / taps.sum()  # and once more, as this function always did: the same bits as before


def zoh(a: np.ndarray, b: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(Phi, Gamma) of x' = A x + B u held constant over dt_s: the exponential of [[A, B], [0, 0]] dt_s,
    built as ``scipy.signal.cont2discrete(..., method="zoh")`` builds it (bit for bit the same),
    without its ~0.5 ms of wrapping around a 20 us ``expm`` (a sweep's analysis runs it per point)."""
    n, m = a.shape[0], b.shape[1]
    if n == 0:
        return np.zeros((0, 0)), np.zeros((0, m))
    em = np.vstack((np.hstack((a, b)), np.zeros((m, n + m))))
    ms = expm(dt_s * em)[:n, :]
    return ms[:, :n], ms[:, n:]


def lead_network(p: np.ndarray, r: np.ndarray, omega_r: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """State space (A, B, C, D) of the PD loops (P_i + s R_i) / (s / omega_r + 1), one state per
    axis (LAMSTF eq. 35): G = R wr + wr (P - R wr) / (s + wr), so x' = -wr x + y, u = wr (P - R wr) x + R wr y.
    ``p``, ``r``: gains per axis; ``omega_r``: roll-off, rad/s."""
    p, r = np.atleast_1d(np.asarray(p, float)), np.atleast_1d(np.asarray(r, float))
    n = len(p)
    return -omega_r * np.eye(n), np.eye(n), np.diag(omega_r * (p - r * omega_r)), np.diag(r * omega_r)
