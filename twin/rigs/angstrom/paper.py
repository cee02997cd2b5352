"""The Angstrom Stage paper's published numbers, as ``maglev-twin reproduce`` checks them
(``server/tools/reproduce/angstrom.py``). Pure Python: no I/O, no numpy.

Ludwick, Trumper, Holmes, "Feedback linearization in a six degree-of-freedom mag-lev stage". SI units throughout.
"""

from __future__ import annotations

# ------------------------------------------------------------------------------ the dampers
PROBE_DAMPING_CONSTANT_N_S_M2 = 6.2e-8
"""b_c of a capacitance probe's squeeze film (eq. 3: 'b_c = 6.2 x 10^-8 Nsm^2')."""
PAD_DAMPING_CONSTANT_N_S_M2 = 9.1e-7
"""b_a of an actuator's damping pad (eq. 5: 'b_a = 9.1 x 10^-7 Nsm^2')."""
PROBE_DAMPING_N_S_M = 6.2e4
"""B_c, one probe's damping at the nominal 100 um film (text after eq. 3: '6.2 x 10^4 Ns/m')."""
PAD_DAMPING_N_S_M = 3.4e4
"""B_a, one actuator's damping at the nominal 300 um film (text after eq. 5: '3.4 x 10^4 Ns/m')."""
PROBE_GAP_M = 100e-6
"""The nominal probe film g_c at which B_c is given (text after eq. 3: '100 um')."""
ACTUATOR_GAP_M = 300e-6
"""The nominal actuator film g_a at which B_a is given (text after eq. 5: '300 um')."""
PROBE_GAP_CUBED_M3, ACTUATOR_GAP_CUBED_M3 = 1e-12, 2.7e-11
"""PROBE_GAP_M ** 3 and ACTUATOR_GAP_M ** 3 written out: the floating-point powers land an ulp
away from the decimal values (B = b / g^3)."""
TWO_DIGITS_TOLERANCE = 1e-2
"""Relative: the four damping values above are printed to two significant digits (half a unit
of the second digit is 0.5-1.5 % of them)."""

# ---------------------------------------------------------------- the constant-velocity scan
SCAN_VELOCITY_M_S = -2e-6
"""The open-loop scan's commanded velocity along x (Sec. Results, Fig. 7: '-2 um/s')."""
SCAN_START_M = 25e-6
"""Where the scan starts in x (Fig. 7: 'from a position at x = +25 um')."""
SCAN_END_M = -20e-6
"""Where it ends (Fig. 7: 'to one at x = -20 um')."""
SCAN_DAMPING_START_N_S_M = 135_300.0
"""b_xx at the scan's start (Fig. 7's text: 'from 135,300 Ns/m')."""
SCAN_DAMPING_END_N_S_M = 369_200.0
"""b_xx at the scan's end (Fig. 7's text: 'to 369,200 Ns/m')."""
SCAN_MAX_ERROR_M = 20e-9
"""The scan's largest deviation from its best-fit line (Fig. 8's text: 'less than 20 nm')."""

# ---------------------------------------------------------------------- steps and the noise
STEP_M = 0.5e-9
"""The position steps of Fig. 9 ('multiple 0.5 nm steps')."""
STEP_BANDWIDTH_HZ = 5.0
"""The position loop's bandwidth for Fig. 9 ('the control bandwidth is set at 5 Hz')."""
MEASUREMENT_BANDWIDTH_HZ = 1.0
"""Fig. 9's measurement filter ('a differential amplifier with a bandwidth of 1 Hz')."""
NOISE_STD_M = 0.05e-9
"""The position's standard deviation at rest through that filter (text before Fig. 9 and
Conclusions: 'about 0.05 nm')."""
