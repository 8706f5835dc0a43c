# A Guettler attack (issue 18, docs/guettler.md): the string starts at rest (initial: rest,
# passed to the simulator by the bringup), the bow at 0 m/s; v_b = a t with a = 2 m/s² up to
# 0.1 m/s (50 ms), then held, at F = 0.5 N and beta = 0.1. What to expect with the default
# model (M2 features), offline: the first slip at 17 ms, then multiple slipping until Helmholtz
# motion sets in at 0.54 s (375 periods); the classifier's windows read multiple_slip until then.
start: {force: 0.5, velocity: 0.0, beta: 0.1}
initial: rest
segments:
  - attack: {duration: 1.0, acceleration: 2.0, velocity: 0.1}
