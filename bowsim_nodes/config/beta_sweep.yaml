# Bow-position sweep at constant force F = 0.5 N and v_b = 0.05 m/s: beta from 0.02 (below the
# minimum force there) to 0.2 (near the maximum force, F_max,hyp = 0.59 N), log-spaced.
start: {force: 0.5, velocity: 0.05, beta: 0.02}
segments:
  - hold: {duration: 0.3}
  - beta_sweep: {duration: 4.0, beta: [0.02, 0.2]}
  - hold: {duration: 0.3}
