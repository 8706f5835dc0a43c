"""Numerical thresholds and compiler flags of bowsim, in one place (spec §3.3, §4.3, §5, §6).

Every tunable number used by the kernels and the filter design lives here, so that a change is
one edit and tests can refer to the same value. Kernels take their ``fastmath`` flags from
:data:`FASTMATH`; never hard-code ``fastmath=`` elsewhere.
"""

from __future__ import annotations

# numba fastmath flag set for every @njit kernel. "nnan" and "ninf" are deliberately absent:
# the kernels detect non-finite state (a diverging run must be reported, not optimised away).
FASTMATH: set[str] = {"nsz", "arcp", "contract", "afn", "reassoc"}  # numba needs a set
NON_NEGATIVE = (1 << 62) - 1
"""Index mask: ``i & NON_NEGATIVE`` tells LLVM that a computed index i >= 0 is not negative.
numba adds wraparound code to a signed index that may be negative (and an unsigned one may
wrap), and then LLVM cannot prove a loop's loads consecutive and leaves the loop scalar
(`bowsim_core.model.headpass`: 4x; the decimator's tap loops: 10x)."""

# --- reflection-function design (spec §3.3, §4.3) -------------------------------------------
FFT_MIN_LENGTH = 32768
"""Minimum FFT length for filter design (§3.3)."""
FFT_ROUND_TRIPS = 16
"""The FFT length is the smallest power of 2 >= max(FFT_MIN_LENGTH, FFT_ROUND_TRIPS x the
longest round trip in samples), which keeps Lorentzian tails from wrapping around (§3.3)."""
FFT_TAIL_FACTOR = 4
"""[E] extension of the §3.3 rule for low-Q lines: N is also >= FFT_TAIL_FACTOR x (tau + the
distance at which the Lorentzian tail of constant-Q damping, half-width a = tau/(2Q) samples,
falls to TRUNCATION_REL of its peak, a/sqrt(TRUNCATION_REL)). Without it the hair's transverse
tip segment at 176.4 kHz (Q = 20) was cut at N/2 by the 32768-point grid."""
TRUNCATION_REL = 1e-5
"""FIR truncation: keep taps up to the last |r| > TRUNCATION_REL x max|r| (§4.3.2 step 2)."""
E_NC_MAX = 1e-3
"""Largest accepted non-causal energy fraction E_nc (§4.3.2 step 1)."""
PASSIVITY_LOG_G_FACTOR = 0.02
"""Designs with ln G > PASSIVITY_LOG_G_FACTOR x pi / Q_line are rejected (§4.3.2 step 4)."""
N_MIN = 8
"""Short-segment threshold in samples (§4.3.4)."""
HAIR_ENERGY_WINDOW = 1e-6
"""[E] Shorter truncation of the low-Q hair kernels allowed by §4.3.2 step 2: keep the taps that
hold all but this fraction of sum r^2 at each end (3-5x fewer taps than the 1e-5 peak rule).
The first five loop modes of both hair lines keep their frequencies and Q's (checked in
tests/test_core2.py against the 1e-5 peak design)."""
LOWPASS_FRACTION_OF_NYQUIST = 0.3
"""Default low-pass cutoff f_c = 0.3 x f_s/2 (§3.1)."""
LOWPASS_TAPER_LO = 0.6
LOWPASS_TAPER_HI = 1.4
"""Raised-cosine taper of H_LP: 1 below 0.6 f_c, 0 above 1.4 f_c (§4.3.1)."""

# --- sample rates (spec §3.3, §4.4) ---------------------------------------------------------
FS_MIN = 44100.0
"""Lowest accepted internal sample rate (Hz)."""
FS_DEFAULT = 88200.0
OUTPUT_RATE_DEFAULT = 44100.0

# --- bridge junction (spec §6.2) ------------------------------------------------------------
MODAL_1D_COS_MIN = 1e-6
"""modal_1d: modes with |cos theta| below this have no X projection and are dropped
(their X-projected mass m/cos^2 theta is infinite)."""

# --- time-varying beta (spec §4.5, recommended method; bowsim_core.model.moving) ------------------
FRAC_DELAY_TAPS = 8
"""Taps of the band-limited fractional-delay kernel that reads arrivals from, and writes
departures into, the delay lines at the moving bow (a Kaiser-windowed sinc)."""
FRAC_DELAY_PHASES = 256
"""Phases of the fractional-delay table (linear interpolation between adjacent phases)."""
FRAC_DELAY_KAISER = 6.0
"""Kaiser window parameter of the fractional-delay kernel."""
MOVING_CONTROL_PERIOD = 256
"""Control period (steps) of the moving-beta end filters: redesigned at the period start if
the smoothed beta moved, and cross-faded over one period (344.5 Hz at 88.2 kHz; §4.5 asks
for <= 1 kHz)."""
MOVING_BETA_QUANTUM = 2e-4
"""[E] The X bridge-end filter is designed at the smoothed beta rounded to this step and
cached (a run that returns to a bow position reuses its designs). Its kept delay then moves in
cross-faded steps of 0.05 samples at 88.2 kHz and is off by at most 0.023 samples (0.004 % of
the period) between steps; the delay lines follow beta exactly every step."""
MOVING_BETA_QUANTUM_NUT = 5e-4
"""[E] The same for the nut-end filters, whose kept delay does not depend on beta: a step
changes only the loss and dispersion of a 0.35 mm longer or shorter finger side (phase error
< 0.04 rad at 13 kHz)."""
MOVING_FFT_LENGTH = 4096
"""FFT length of the end-filter designs (their bulk delay is removed, so they are short)."""
MOVING_HOLD_X_NUT = 0.45
"""[E] Delay (one way, as a fraction of the string's one-way delay L/c0) that the X string's
nut-end filter keeps instead of the delay line: room for the dispersive precursor of the
finger-side reflection function (up to 0.4 of the round trip; the filter must stay causal).
The bow's fractional positions still move at the physical rate on this side."""
MOVING_KAPPA_X_BRIDGE = 0.5
MOVING_HOLD_X_BRIDGE_MIN = 9.0
"""[E] The X bridge-end filter keeps MOVING_HOLD_X_BRIDGE_MIN samples (its low-pass pulse)
plus (1 - MOVING_KAPPA_X_BRIDGE) of the bridge-side one-way delay (its dispersive precursor);
the X line carries the rest, which follows beta at the physical rate, while the kept share
follows it through the control-rate redesign (cross-faded). The largest causal split
(6.5 + 0.36 D_B samples, E_nc <= 1e-3) left the free string's Q at 479-539 for n <= 10
(the truncated precursor, §4.3.2 step 3); with 9 + 0.5 D_B, E_nc <= 5e-7 over beta_line-0.5
and Q is within 1 % of the fixed-beta path's (rigid bridge, beta = 0.09-0.45). Smaller beta
runs the lumped form (``MOVING_LINE_HYSTERESIS``)."""
MOVING_HOLD_T_NUT = 12.0
"""[E] One-way delay (samples) kept in the torsional nut-end filter (low-pass pulse and
Lorentzian tail; torsion is not dispersive)."""
MOVING_MIN_LINE_DELAY = 4.0
"""Least fractional line delay (samples) at the bow: half the fractional-delay kernel, so
that reads only use computed samples and writes only land in the future."""
MOVING_LINE_HYSTERESIS = 0.1
"""[E] The X bridge side runs as a delay line only while the bow position over the coming
control period keeps its line delay >= MOVING_MIN_LINE_DELAY (beta >= beta_line = 0.0865 at
88.2 kHz); below, it is lumped (§4.3.5) into a §4.3.4 fractional pure delay that follows
beta every step (`bowsim_core.model.moving`). The line comes back once the period's
lowest beta is >= (1 + MOVING_LINE_HYSTERESIS) beta_line, so a bow resting near beta_line
does not switch back and forth."""
MOVING_NUT_BLOCK = 32
"""[E] The nut-end filters compute up to this many outputs in one pass
(`bowsim_core.model.lines._nut_outputs`): their inputs, the waves arriving at the nut, are final
D - 4 steps ahead (D the line delay), so a block of L <= D - 5 outputs, cut at control-period
starts, reads each tap window once for all of them instead of once per step. An output does
not depend on the block it is computed in."""
MOVING_PROBE_MIN_GAP = 9.0
"""Least distance (samples of X travel) between the moving bow and a probe on the nut side
for the probe to be read off the line: the taps of the read at the probe and those of the
bow's writes must not meet, and every write the read touches must be done."""
MOVING_MIN_SHORT_DELAY = 2.0
"""Least torsional bridge-side round trip (samples) on the moving path: the centred 4-tap
Lagrange read needs the four steps around n - 2 D_TB to be computed. Sets beta_min =
MOVING_MIN_SHORT_DELAY c_t / (2 L f_s) = 0.0174 at 88.2 kHz with torsion."""
MOVING_TABLE_STEP_BRIDGE = 2e-3
"""[E] Step in beta of the bridge-end design table (`bowsim_core.model.moving.EndTables`); a design
between entries is their linear interpolation (taps). The kept delay of this filter grows with
beta (0.5 D_B), by 0.30 samples per step at 88.2 kHz, so the interpolation dips the response
midway between entries by at most 1.1 % at f_c (0.3 % at f_c/2)."""
MOVING_TABLE_STEP_NUT = 4e-3
"""[E] Step in beta of the nut-end design tables. Their kept delay is fixed; between entries
only the dispersion of a 2.8 mm longer or shorter finger side changes (0.30 rad at 13 kHz), a
midway dip of at most 1.1 % at f_c."""
