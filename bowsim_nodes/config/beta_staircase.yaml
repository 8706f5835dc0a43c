# Schelleng-style staircase over the bow position at F = 0.5 N, v_b = 0.05 m/s: ten
# log-spaced steps from beta = 0.02 to 0.2 (the seed's map columns, every other one), held
# 0.5 s each so that each step settles and is classified.
start: {force: 0.5, velocity: 0.05, beta: 0.02}
segments:
  - staircase: {steps: 10, step_duration: 0.5, beta: [0.02, 0.2], spacing: log}
