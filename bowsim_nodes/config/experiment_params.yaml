# ROS parameters of the bowsim nodes, SI units (see each node's parameter descriptions).
# Use:  ros2 launch bowsim_nodes experiment.launch.py params_file:=<this file>
#       python -m bowsim_nodes.bringup --params-file <this file>
# Keys match any namespace (/**/name). Write floats with a decimal point (1.0, not 1).
/**/simulator:
  ros__parameters:
    # block_size: 441            # output samples per block; default 441 (10 ms) in
                                 # realtime mode, 4410 (100 ms) in fast mode
    beta_tolerance: 0.001        # relative beta change that moves the bow (moving-bow path)
    gil_switch_interval_s: 0.0001  # fast mode: the process's Python thread switch interval
    default_force: 0.5           # controls before any gesture arrives [N, m/s, 1]
    default_velocity: 0.05
    default_beta: 0.1
    bad_input: clamp             # clamp | reject
    features:
      body: modal_1d             # rigid | modal_1d | modal_2d
      torsion: true
      bending_stiffness: true
      forward_slip: true
    friction: {mu_s: 0.8, mu_d: 0.3, v0: 0.1}
    numerics:
      probe_position: 0.138      # [m] from the bridge
/**/gesture:
  ros__parameters:
    control_rate: 1000.0         # [Hz]
    samples_per_message: 10      # the bringup and launch file use 100 in fast mode
    lead_s: 0.3                  # publish this far ahead of the simulator's sim time [s]
    bad_input: clamp
/**/classifier:
  ros__parameters:
    window_s: 0.1
    hop_s: 0.01
