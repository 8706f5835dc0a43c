# bowsim default model parameters (spec physics-model.md section 3), SI units.
# This is ModelParams() written out; tests/test_params.py keeps the two equal. Copy it and edit
# the values you need; every key is optional and unknown keys are rejected.
# null: stick.Q -> use the table's Q column; *.table -> the shipped SYNTHETIC table;
# numerics.lowpass_cutoff_hz -> 0.3 x fs/2; features.hair_transverse -> follows dual_polarization.
string:
  f0: 146.8
  L: 0.69
  T: 111.0
  Z0: 0.55
  Q: 500.0
  B: 0.0003
  Z_t: 1.8
  c_t: 1060.0
  Q_t: 45.0
friction:
  mu_s: 0.8
  mu_d: 0.3
  v0: 0.1
hair:
  mu_h: 0.0077
  L_h: 0.65
  T_h: 60.0
  Q_t: 20.0
  bow_beta: 0.31
  Z_bL0: 4.0
  c_L: 2300.0
  Q_L: 10.0
stick:
  Q: 10.0
  table: null
body:
  table: null
numerics:
  fs: 88200.0
  lowpass_cutoff_hz: null
  output_rate: 44100.0
  probe_position: 0.138
features:
  body: modal_1d
  dual_polarization: false
  hair_transverse: null
  hair_longitudinal: false
  stick_modes: false
  torsion: true
  bending_stiffness: true
  forward_slip: true
