# Bow-position sweep at constant force F = 0.5 N and v_b = 0.05 m/s: beta from 0.02 (below the
# minimum force there) to 0.2 (near the maximum force, F_max,hyp = 0.59 N), log-spaced.
# NOTE: the current core builds one model per bow position (time-varying beta, spec §4.5, is
# not implemented), so the simulator re-places the bow, restarting the string from the §11
# sawtooth, whenever beta has moved by its beta_tolerance. A continuous sweep is then a fast
# series of restarts; for regime labels per bow position use beta_staircase.yaml.
start: {force: 0.5, velocity: 0.05, beta: 0.02}
segments:
  - hold: {duration: 0.3}
  - beta_sweep: {duration: 4.0, beta: [0.02, 0.2]}
  - hold: {duration: 0.3}
