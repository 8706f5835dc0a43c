# The oscillation regime of one analysis window, from the regime classifier (spec section 14).
# Published on /classifier/regime (one per window) and /classifier/regime_change (only when the regime differs from the previous window's).

# Regimes (values of the regime field).
# Helmholtz motion: one slip per nominal period, slip duty close to beta.
uint8 HELMHOLTZ = 0
# Multiple slip: more than one slip per period, or a long slip (double slip, period doubling).
uint8 MULTIPLE_SLIP = 1
# Aperiodic: no clear period.
uint8 APERIODIC = 2
# Anomalous low frequency: period ratio >= 1.2 with fewer than 1.5 slips per period.
uint8 ALF = 3
# Raman higher type: the motion repeats m times per nominal period, or one very short slip per period.
uint8 RAMAN_HIGHER = 4
# Decayed: the bridge force has decayed (RMS below 5 % of the Helmholtz level).
uint8 DECAYED = 5
# Stuck: no slip in the window.
uint8 STUCK = 6
# Continuous slip: slipping more than 98 % of the window.
uint8 CONTINUOUS_SLIP = 7
# Unknown: not classified, e.g. a window that spans a gap in the data.
uint8 UNKNOWN = 8
# Free: the bow is lifted (F_nom < 1 mN) or stopped (|v_b| < 1 mm/s) over the whole window; the string rings freely.
uint8 FREE = 9

# stamp: sim time of the end of the window. frame_id: "classifier".
std_msgs/Header header
# Index of the first sample of the window at sample_rate [samples].
uint64 window_start_sample
# Index one past the last sample of the window at sample_rate [samples].
uint64 window_end_sample
# Sample rate of the analysed signals [Hz].
float64 sample_rate
# Regime, one of the constants above.
uint8 regime
# Lower-case name of the regime, e.g. "helmholtz", "multiple_slip", "alf".
string regime_name
# Period ratio q = detected period / nominal period 1/f0 [1]; 0 if no period was found.
float64 period_ratio
# Slips per detected period k [1].
float64 slips_per_period
# Slip duty d = fraction of non-stick samples in the window [1].
float64 slip_duty
# Normalised autocorrelation of the bridge force at the detected period, rho [1], in [-1, 1].
float64 correlation
# Raman order m (motion repeats m times per nominal period) for raman_higher; 0 otherwise.
uint8 raman_order
# Confidence of the label [1], in [0, 1].
float64 confidence
