# Crescendo across the Schelleng wedge at two bow positions (the demo gesture), v_b = 0.05 m/s.
# Rough wedges (spec §15.2; F_max,hyp with Z_eff, F_min from the modal maps):
#   beta = 0.1:  about 0.1 N .. 1.0 N      beta = 0.05: about 0.3 N .. 1.85 N
# Each crescendo starts low and ends above F_max, so the classifier should report
# helmholtz in the middle and non-Helmholtz motion at the end. Between them the force falls
# back into the beta = 0.1 wedge (Helmholtz again) and the bow slides to beta = 0.05 in
# 0.3 s (the moving-bow path, spec §4.5), keeping the Helmholtz motion.
start: {force: 0.1, velocity: 0.05, beta: 0.1}
segments:
  - hold: {duration: 0.3}
  - crescendo: {duration: 2.5, force: 2.5}
  - diminuendo: {duration: 0.3, force: 0.5}
  - hold: {duration: 0.4}
  - ramp: {duration: 0.3, beta: 0.05}
  - crescendo: {duration: 2.5, force: 2.5}
