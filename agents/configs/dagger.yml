# DAgger with the Newton expert labelling the learner's states (agents/imitation.py), keyed by env id like the zoo's files.
# The zoo has no DAgger; newtonpf train --algo dagger reads this file.
# n_timesteps: env steps in all; the expert drives demo_timesteps of them, then the learner round_timesteps per round.
# The reactive expert labels (its action is a function of the state alone, and cheap); the learner also sees the
# damper's geometry (gap_rows) and pays the damper loss (safety_weight). Without those two, DAgger from lookahead
# labels reached 24 % on the medium test scenes with 74 % collisions (README). The loss is the hinge form, which
# grows with the push, at weight 100 and asking for the safety filter's 5 mm bound: at 500,000 steps 45.3 % with
# 33.1 % collisions on those scenes, against 42.7 % and 43.5 % for the scale form at weight 10 (README, imitation).
# pretrained:dagger-medium is this recipe run to --steps 1000000 (its card; seeds 1 and 2 reached 52.5 and 57.5 %,
# README, imitation). max_grad_norm: 1.0 steadied the fit but did not lower the collisions; policy: BarrierPolicy (a
# learned push away from each gap) and proximity_weight (10 or 30) lost success or collided more; takeover_distance: 0
# (the expert acts where the learner would break the damper's bound) lowered the collisions by 0.6 and 8.2 points over two
# seeds, to 33 %, at a cost in success for one. features_extractor_class=ProximityExtractor (bounded sharp functions of
# each gap) cut them to 3.4 and 10.3 % at 500,000 steps, at the same or higher success, and seed 0 to 2.5 % at 56.5 % success by
# 901,570 steps (README, imitation). It is not in this entry, because this entry retrains pretrained:dagger-medium (and
# ppo_from_dagger starts from that learner): dagger_ensemble.yml is this entry with it, fit_pairs and two learners, the
# recipe of pretrained:dagger-ensemble-medium. The other levels share the entry untried: it was measured on medium only.
NewtonPF/PlanarReach-v1: &planar
  policy: MultiInputPolicy
  n_timesteps: !!float 5e5
  demo_timesteps: !!float 6e4
  round_timesteps: !!float 4e4
  epochs: 10
  batch_size: 256
  learning_rate: !!float 1e-3
  policy_kwargs: "dict(features_extractor_class=StandardizedExtractor, net_arch=dict(pi=[256, 256, 256], vf=[256, 256]), log_std_init=-2.0)"
  expert_lookahead: 0
  expert_gains: margin
  safety_weight: 100
  safety_loss: hinge
  safety_distance: 0.005
  env_kwargs: {gap_rows: true}

NewtonPF/PlanarReachEasy-v1: *planar
NewtonPF/PlanarReachHard-v1: *planar
NewtonPF/PlanarReachSparse-v1: *planar
