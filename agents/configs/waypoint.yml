# Learned waypoints (agents/waypoints.py), keyed by env id like the zoo's files; newtonpf train --algo waypoint reads it.
# n_scenes training scenes, each with the direct route and n_candidates waypoints run in the model.
NewtonPF/PlanarReach-v1: &planar
  n_scenes: 2000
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
