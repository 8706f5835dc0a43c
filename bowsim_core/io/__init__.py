"""Files: MCAP runs, the shipped data tables, the topic table, outputs written whole.

MCAP runs in rosbag2's conventions (`mcap_io`), the body and stick tables and other shipped
data (`data`), the graph's topic names and types (`topics`), and files that appear only once
complete (`outputs`). The bottom wing: it imports nothing else of bowsim_core but `errors`.
"""
