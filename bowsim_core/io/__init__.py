"""Files and views: MCAP runs, data tables, Rerun views, outputs written whole.

MCAP runs in rosbag2's conventions (`mcap_io`), the shipped data tables (`data`), the Rerun
views (`viz`, with the Schelleng and Guettler planes in `plane` and a video in `video_viz`),
and files that appear only once complete (`outputs`).
"""
