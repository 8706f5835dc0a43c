# Recorded-player-data example. player_synthetic.csv is SYNTHETIC (generated, not measured):
# a down bow and an up bow with a swell in force and a slight drift of the bow position.
player_data:
  file: player_synthetic.csv
  columns: {time: time_s, force: force_N, bow_position: bow_position_m,
            bow_bridge_distance: bow_bridge_distance_mm}
  units: {time: s, force: N, bow_position: m, bow_bridge_distance: mm}
  string_length: 0.69
  smoothing_s: 0.003
