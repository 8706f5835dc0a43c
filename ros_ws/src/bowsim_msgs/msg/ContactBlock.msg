# A block of bow-string contact signals from the simulator, published on /sim/contact.
# Sample i of every array is at sim time header.stamp + i / sample_rate; all arrays have the same length.

# Contact states (values of the state array).
# The string sticks to the hair: sliding velocity is 0.
uint8 STATE_STICK = 0
# Backward slip, s < 0: the string flies back against the bow (Helmholtz slip).
uint8 STATE_SLIP_BACKWARD = 1
# Forward slip, s > 0: the string slips ahead of the bow.
uint8 STATE_SLIP_FORWARD = 2
# Free: the effective bow force is 0, no friction acts.
uint8 STATE_FREE = 3

# stamp: sim time of sample 0. frame_id: "contact".
std_msgs/Header header
# Index of sample 0 at sample_rate since the start (or last reset) of the simulation [samples].
uint64 first_sample
# Samples per second of every array in this block [Hz].
float64 sample_rate
# Friction force f on the string along X [N].
float64[] friction_force
# Sliding velocity s = contact velocity of the string minus that of the hair, along X [m/s].
float64[] sliding_velocity
# Contact velocity of the string surface along X, v_c = v_tr + w [m/s].
float64[] contact_velocity
# Contact state per sample, one of the STATE_* constants.
uint8[] state
# Effective bow force F_eff = max(0, F_nom + F_fluc) [N].
float64[] effective_force
# Effective bow speed at the contact, V_bEff (= v_b without longitudinal hair) [m/s].
float64[] effective_bow_velocity
# Fluctuating normal force F_fluc from the Y contact, seed Eq. 8 [N] (zero without dual polarisation).
float64[] fluctuating_force
# Common Y velocity of string and hair at the contact, V_match, seed Eq. 7 [m/s].
float64[] match_velocity
# Nominal bow force F_nom in effect (the interpolated gesture) [N].
float64[] nominal_force
# Nominal bow speed v_b in effect (the interpolated gesture) [m/s].
float64[] nominal_bow_velocity
# Bow position beta in effect (the interpolated gesture) [1].
float64[] beta
