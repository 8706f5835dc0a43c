# A block of bridge signals from the simulator, published on /sim/bridge.
# Sample i of every array is at sim time header.stamp + i / sample_rate; all arrays have the same length.
# Bridge signals lead physical time by half the bridge-side round trip (beta * P0 / 2), see msgs_docs.

# stamp: sim time of sample 0. frame_id: "bridge".
std_msgs/Header header
# Index of sample 0 at sample_rate since the start (or last reset) of the simulation [samples].
uint64 first_sample
# Samples per second of every array in this block [Hz].
float64 sample_rate
# Force of the string on the bridge along X, F_br,X [N].
float64[] force_x
# Force of the string on the bridge along Y, F_br,Y [N] (zero without dual polarisation).
float64[] force_y
# Velocity of the bridge notch along X, V_XB [m/s] (zero for a rigid bridge).
float64[] velocity_x
# Velocity of the bridge notch along Y, V_YB [m/s] (zero unless body is modal_2d).
float64[] velocity_y
