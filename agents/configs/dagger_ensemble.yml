# The best imitation recipe so far: dagger.yml's DAgger with the proximity features, a capped fit, and two learners
# whose mean action the agent acts. newtonpf train --algo dagger --config agents/configs/dagger_ensemble.yml reads it.
# features_extractor_class=ProximityExtractor (bounded sharp functions of each link's gap, agents/proximity_features.py)
# cut the learners' collisions on the medium test scenes from 33 to 42 % to 3 to 10 % at 500,000 steps (README,
# imitation). fit_pairs: 200000 has each pass of a fit visit 200,000 pairs, so that a late round's fit stops growing
# with the data set: without it two such learners run to 1,000,000 steps side by side took 134 and 143 min, past
# the 90 a shipped agent may take. ensemble: 2 trains two learners (seeds 2S and 2S + 1 for --seed S) side by side and
# saves one agent that acts the mean of their actions (agents/ensemble.py), which collides less than either alone:
# without the cap, 1.5 % against 2.5 and 4.1 % on those scenes. pretrained:dagger-ensemble-medium is this file with
# --seed 0 --steps 1000000 (its card). The other levels share the entry untried: it was measured on medium only.
NewtonPF/PlanarReach-v1: &planar
  policy: MultiInputPolicy
  n_timesteps: !!float 5e5
  demo_timesteps: !!float 6e4
  round_timesteps: !!float 4e4
  epochs: 10
  fit_pairs: 200000
  batch_size: 256
  learning_rate: !!float 1e-3
  policy_kwargs: "dict(features_extractor_class=ProximityExtractor, net_arch=dict(pi=[256, 256, 256], vf=[256, 256]), log_std_init=-2.0)"
  expert_lookahead: 0
  expert_gains: margin
  safety_weight: 100
  safety_loss: hinge
  safety_distance: 0.005
  env_kwargs: {gap_rows: true}
  ensemble: 2

NewtonPF/PlanarReachEasy-v1: *planar
NewtonPF/PlanarReachHard-v1: *planar
NewtonPF/PlanarReachSparse-v1: *planar
