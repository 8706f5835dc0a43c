# Seed case of Fig. 3 (Mansour, Woodhouse & Scavone 2013): beta = 0.037, F = 0.544 N,
# v_b = 0.05 m/s, held constant (the gesture node keeps the last sample after the script ends).
# What to expect: with the default SYNTHETIC body (modal_1d, spec §6.5) this cell lies just
# below the minimum bow force, so the classifier labels it multiple_slip in every window:
# irregular at first (k = 2.5-3.8), double slip (k = 2.0) from about 0.4 s on, with dual
# polarisation and the 2-D body too (Helmholtz from about 0.6 N). The offline map M2
# (docs/schelleng.md) puts F_min at this beta near 0.59 N, 2.3 x the Woodhouse (1993) estimate
# of 0.25 N, inside the spec's expected 1.9-3.0 x; this point is the 20 x 20 grid cell just
# below it. The seed ran it with its measured cello (not available). With
# features body=rigid the case is helmholtz by the window ending at t = 0.2 s.
start: {force: 0.544, velocity: 0.05, beta: 0.037}
segments:
  - hold: {duration: 1.0}
