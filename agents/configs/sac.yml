# SAC on the planar reach tasks, in rl-baselines3-zoo's format (keyed by env id).
# About 120 env steps/s with 2 envs on the 2-core CI machine (one gradient step per env step dominates),
# so 5e5 steps take about 70 minutes.
NewtonPF/PlanarReach-v1: &planar
  policy: MultiInputPolicy
  n_timesteps: !!float 5e5
  n_envs: 2
  buffer_size: 500000
  learning_starts: 10000
  batch_size: 256
  learning_rate: !!float 3e-4
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  policy_kwargs: "dict(net_arch=[256, 256])"

NewtonPF/PlanarReachEasy-v1: *planar
NewtonPF/PlanarReachHard-v1: *planar
NewtonPF/PlanarReachSparse-v1: *planar
