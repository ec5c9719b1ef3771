# Learned waypoints (agents/waypoints.py), keyed by env id like the zoo's files; newtonpf train --algo waypoint reads it.
# n_scenes training scenes, each with the direct route and n_candidates waypoints run in the model, for each of the
# ensemble's scorers, which train side by side (one process each) and act by their mean logit.
# Two scorers of 8,000 scenes each train the shipped waypoint-hard (58 min from scratch on the 2-core CI machine; 81 min
# on a slower AMD EPYC one, 48 min there once plan's loop was compiled for these routes, 42 min with the waypoint draw
# compiled too; benchmarks/waypoint_outcomes.py times the work), three the shipped waypoint-medium (65 min from scratch
# on that AMD EPYC machine, compiled routes). A third scorer gained on medium's validation scenes, not on hard's, and
# three of 5,334 scenes lost there to two of 8,000 (80.7 against 82.0 % on 1,500 validation scenes). Until 2026-12-17 it
# was one scorer of 2,000 scenes (about 11 min), then one of 8,000 (about 45 to 50 min), then two; each step gained
# about 1 to 2 points of validation success (README, "The hybrid: learned waypoints").
NewtonPF/PlanarReachHard-v1: &planar
  ensemble: 2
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
NewtonPF/PlanarReach-v1:
  <<: *planar
  ensemble: 3
