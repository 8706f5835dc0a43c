"""Named constants shared by the kernels, the classifier and the message contract.

The integer values are part of the wire contract (bowsim_msgs/ContactBlock.STATE_* and
bowsim_msgs/RegimeLabel.*) and must not change.
"""

# Contact state per sample (spec section 5.3).
STICK = 0
SLIP_BACKWARD = 1  # slip-, s < 0 (Helmholtz flyback)
SLIP_FORWARD = 2  # slip+, s > 0
FREE = 3  # F_eff = 0

STATE_NAMES = ("stick", "slip_backward", "slip_forward", "free")

# Oscillation regimes (spec section 14); "free" (step 0, bow lifted or stopped) came last, so
# the earlier codes kept their values.
REGIMES = (
    "helmholtz",
    "multiple_slip",
    "aperiodic",
    "alf",
    "raman_higher",
    "decayed",
    "stuck",
    "continuous_slip",
    "unknown",
    "free",
)
REGIME_CODE = {name: code for code, name in enumerate(REGIMES)}
