# A block of bow-gesture control samples: the player's input to the simulator.
# Published on /gesture/controls by the gesture node. Any node that publishes this type on
# that topic (a bowing machine, a sensor driver, a replay) replaces the gesture node.
# Control sample i of the block applies at sim time header.stamp + i / control_rate; the
# simulator interpolates linearly between control samples to its own sample rate.
# force, velocity and beta have the same length (one entry per control sample, >= 1).

# stamp: sim time of control sample 0. frame_id: the gesture source, e.g. "script:crescendo.yaml", "csv:player.csv", "live".
std_msgs/Header header
# Messages this publisher sent before this one: 0, 1, 2, ... without gaps, never reset (a gesture
# restart keeps counting). The simulator counts a jump as lost messages; a step back starts a new stream.
uint64 sequence
# Index of control sample 0 on the control-rate timeline, counted from the start of the gesture [samples].
uint64 first_sample
# Control samples per second [Hz], > 0.
float64 control_rate
# Nominal bow force F_nom, normal to the string along +Y [N], >= 0.
float64[] force
# Bow speed v_b along +X [m/s]; a bow change flips its sign.
float64[] velocity
# Bow position beta = bow-bridge distance / vibrating string length [1], in (0, 0.5).
float64[] beta
