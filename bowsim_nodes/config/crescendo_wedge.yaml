# Crescendo across the Schelleng wedge at two bow positions (the demo gesture), v_b = 0.05 m/s.
# Rough wedges (spec §15.2; F_max,hyp with Z_eff, F_min from the prototype's modal maps):
#   beta = 0.1:  about 0.1 N .. 1.0 N      beta = 0.05: about 0.3 N .. 1.85 N
# Each crescendo starts below F_min and ends above F_max, so the classifier should report
# non-Helmholtz -> helmholtz -> non-Helmholtz twice. The bow is re-placed at beta = 0.05 at a
# light force in between.
start: {force: 0.1, velocity: 0.05, beta: 0.1}
segments:
  - hold: {duration: 0.3}
  - crescendo: {duration: 2.5, force: 2.5}
  - constant: {duration: 0.3, force: 0.2, beta: 0.05}
  - crescendo: {duration: 2.5, force: 2.5}
