# SAC learning a residual on the reactive Newton expert (gym_newtonpf/residual.py), in rl-baselines3-zoo's format.
# newtonpf train zeroes the actor's last layer (agents.training.zero_final_action_layer), so the deterministic correction
# starts at 0, exactly the expert; the zoo's trainer starts it at SB3's full-scale random initialisation.
NewtonPF/PlanarReach-v1: &planar
  policy: MultiInputPolicy
  env_wrapper: gym_newtonpf.residual.ResidualAction
  n_timesteps: !!float 5e5
  n_envs: 2
  buffer_size: 500000
  learning_starts: 2000
  batch_size: 256
  learning_rate: !!float 3e-4
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  # A small initial entropy weight: the correction should start near zero, not at uniform noise.
  ent_coef: auto_0.01
  policy_kwargs: "dict(net_arch=[256, 256])"

NewtonPF/PlanarReachEasy-v1: *planar
NewtonPF/PlanarReachHard-v1: *planar
