# Learned waypoints (agents/waypoints.py), keyed by env id like the zoo's files; newtonpf train --algo waypoint reads it.
# n_scenes training scenes, each with the direct route and n_candidates waypoints run in the model.
# 8,000 scenes train the shipped waypoint-medium and waypoint-hard (about 45 to 50 min each on the 2-core CI machine);
# until 2026-12-17 it was 2,000 (about 11 min, some 2 points less validation success; README, "More training scenes").
NewtonPF/PlanarReach-v1: &planar
  n_scenes: 8000
  n_candidates: 16
  act_candidates: 64
  obstacle_slots: 16
  epochs: 40
  batch_size: 256
  learning_rate: !!float 1e-3
  hidden: [256, 256]
  gains: margin

NewtonPF/PlanarReachEasy-v1: *planar
NewtonPF/PlanarReachHard-v1: *planar
