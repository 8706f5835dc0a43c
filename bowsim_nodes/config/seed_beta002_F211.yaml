# Seed case of Fig. 4 (Mansour, Woodhouse & Scavone 2013): beta = 0.02, F = 2.11 N,
# v_b = 0.05 m/s, held constant. The seed ran it with the longitudinal bow hair on
# (features.hair_longitudinal: true, Z_bL0 = 4 N s/m).
start: {force: 2.11, velocity: 0.05, beta: 0.02}
segments:
  - hold: {duration: 1.0}
