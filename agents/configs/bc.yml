# Behaviour cloning of the Newton expert (agents/imitation.py), keyed by env id like the zoo's files.
# The zoo has no BC; newtonpf train --algo bc reads this file. n_timesteps: expert env steps to imitate.
NewtonPF/PlanarReach-v1: &planar
  policy: MultiInputPolicy
  n_timesteps: !!float 2e5
  epochs: 30
  batch_size: 256
  learning_rate: !!float 1e-3
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256, 256], vf=[256, 256]), log_std_init=-2.0)"
  expert_lookahead: 16
  expert_gains: margin

NewtonPF/PlanarReachEasy-v1: *planar
NewtonPF/PlanarReachHard-v1: *planar
NewtonPF/PlanarReachSparse-v1: *planar
