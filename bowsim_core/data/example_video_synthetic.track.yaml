# bowsim track geometry: pixel (column, row); each line's start -> end is + of its component
lines:
  x:
  - - 20.0
    - 23.5
  - - 171.0
    - 23.5
mm_per_px: 0.01
position: 0.138
band_px: 15.0
frame_rate: 20000.0
beta: 0.1
synthetic: true
description: SYNTHETIC video rendered by bowsim from a base-model run (beta 0.1, v_b
  0.05 m/s, F 0.4 N, last 1000 frames of 0.4 s) at CNR 20
