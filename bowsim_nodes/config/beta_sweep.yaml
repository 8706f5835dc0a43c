# Bow-position sweep at constant force F = 0.5 N and v_b = 0.05 m/s: beta from 0.02 (below the
# minimum force there) to 0.2 (near the maximum force, F_max,hyp = 0.59 N), log-spaced.
# The bow slides along the string over the whole sweep (moving-bow path, spec §4.5; it takes
# beta >= 0.0174, and below beta = 0.0865 the bridge side is lumped, see bowsim_core.model.moving);
# only the run's start re-places the bow (counted as beta_replaced in /diagnostics), with every
# feature set. With every seed feature on (modal_2d, dual polarisation, both hair lines, stick
# modes) the string stays in double slip up to beta = 0.076 (it enters the wedge, which starts
# at 0.045 for this force, from multiple slip below F_min), is Helmholtz from there to about
# 0.13, and leaves it above, where this body's F_max dips below 0.5 N (docs/schelleng.md, M5).
# For regime labels per bow position see also beta_staircase.yaml.
start: {force: 0.5, velocity: 0.05, beta: 0.02}
segments:
  - hold: {duration: 0.3}
  - beta_sweep: {duration: 4.0, beta: [0.02, 0.2]}
  - hold: {duration: 0.3}
