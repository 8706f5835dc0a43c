"""ROS 2 nodes of bowsim: thin adapters around bowsim_core."""
