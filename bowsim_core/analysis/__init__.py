"""What is done with runs: classification, maps, diagrams, fits and comparisons.

The §14 classifier (`classifier`), Schelleng maps and bounds (§13, §15: `schelleng`,
`schelleng_bounds`, `schelleng_plot`), Guettler diagrams (`guettler`, `guettler_map`,
`guettler_plot`), admittance fits (§6.3: `admittance`), video traces and comparisons (`trace`,
`video`, `video_render`, `compare`), the seed's cases (`seed_cases`), sweeps (`sweep`).
"""
