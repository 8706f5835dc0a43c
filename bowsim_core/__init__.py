"""bowsim_core: ROS-free numerics of the bowsim bowed-string simulator.

The McIntyre-Schumacher-Woodhouse waveguide model of the seed paper (Mansour, Woodhouse &
Scavone 2013) as specified in shared/design/physics-model.md ("the spec"). This package never
imports rclpy; the ROS 2 nodes in bowsim_nodes are thin adapters around it.
"""

__version__ = "0.1.0"
