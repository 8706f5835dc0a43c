# The configuration of the running simulation, published latched (transient local) on /sim/config
# when the simulator starts, on every accepted parameter change and on reset.

# stamp: sim time at which this configuration took effect. frame_id: "simulator".
std_msgs/Header header
# Unique id of this run (also the Rerun recording id and MCAP provenance key).
string run_id
# bowsim software version (PEP 440).
string software_version
# git revision of the bowsim source, or "unknown".
string git_revision
# Body model: "rigid", "modal_1d" or "modal_2d".
string body
# Second (Y) string polarisation with the transverse hair line on.
bool dual_polarization
# Transverse (Y) bow-hair waveguide on.
bool hair_transverse
# Longitudinal (X) bow-hair waveguide on.
bool hair_longitudinal
# Bow-stick modes at the tip on.
bool stick_modes
# Torsional string waves on.
bool torsion
# Bending stiffness (dispersion) of the string on.
bool bending_stiffness
# Forward slip (string slipping ahead of the bow) allowed.
bool forward_slip
# Internal simulation sample rate f_s [Hz].
float64 sample_rate
# Sample rate of the published signal blocks [Hz].
float64 output_sample_rate
# Samples per published block at output_sample_rate [samples].
uint32 block_size
# Low-pass cut-off of the reflection functions f_c [Hz].
float64 lowpass_cutoff_hz
# The complete parameter set as YAML, SI units (string, friction, bow, body, numerics).
string parameters_yaml
# Paths of the data files in use (body modal table, bow-stick table).
string[] data_files
# SHA-256 hex digests of the data files, same order as data_files.
string[] data_file_sha256
# Source of the bow gesture, e.g. "topic:/gesture/controls".
string gesture_source
# The string's state at the run's start: "sawtooth" (the ideal Helmholtz motion, spec §11) or
# "rest" (string, torsion, body, hair and stick at rest: an attack). Recordings made before
# this field existed lack it.
string initial_condition
