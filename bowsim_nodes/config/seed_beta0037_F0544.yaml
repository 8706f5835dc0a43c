# Seed case of Fig. 3 (Mansour, Woodhouse & Scavone 2013): beta = 0.037, F = 0.544 N,
# v_b = 0.05 m/s, held constant (the gesture node keeps the last sample after the script ends).
start: {force: 0.544, velocity: 0.05, beta: 0.037}
segments:
  - hold: {duration: 1.0}
