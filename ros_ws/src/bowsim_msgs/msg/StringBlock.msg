# A block of string signals from the simulator, published on /sim/string.
# Sample i of every array is at sim time header.stamp + i / sample_rate; all arrays have the same length.
# X is the bowing direction (+X = direction of bow motion), Y is perpendicular to X and points from the bow into the string.

# stamp: sim time of sample 0 (= first_sample / sample_rate). frame_id: "string".
std_msgs/Header header
# Index of sample 0 at sample_rate since the start (or last reset) of the simulation [samples].
uint64 first_sample
# Samples per second of every array in this block [Hz].
float64 sample_rate
# Distance of the probe point from the bridge along the string [m].
float64 probe_position
# Translational string velocity at the bow point along X, v_tr [m/s].
float64[] bow_point_velocity
# Torsional surface velocity of the string at the bow point, w = a * Omega, along X [m/s].
float64[] torsion_velocity
# String displacement at the probe point along X [m].
float64[] probe_displacement_x
# String displacement at the probe point along Y [m] (zero without dual polarisation).
float64[] probe_displacement_y
# String velocity at the probe point along X [m/s].
float64[] probe_velocity_x
# String velocity at the probe point along Y [m/s] (zero without dual polarisation).
float64[] probe_velocity_y
