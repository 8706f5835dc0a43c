"""Rerun views of runs and results (ros-integration.md §3).

The run layout and its logger (`viz`, the live bridge and ``bowsim rrd`` alike), the
Schelleng and Guettler planes (`plane`), the high-speed video and the comparison views
(`video_viz`).
"""
