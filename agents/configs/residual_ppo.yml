# PPO learning a residual on the reactive Newton expert (gym_newtonpf/residual.py), in rl-baselines3-zoo's format.
# newtonpf train zeroes the actor's last layer (agents.training.zero_final_action_layer), so the mean correction starts
# at 0 and training at the expert, with a little noise (sigma 0.14 x 0.5); the zoo's trainer keeps SB3's near-zero start.
NewtonPF/PlanarReach-v1: &planar
  policy: MultiInputPolicy
  env_wrapper: gym_newtonpf.residual.ResidualAction
  n_timesteps: !!float 3e6
  n_envs: 2
  n_steps: 1024
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 1e-4
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), log_std_init=-2.0)"

NewtonPF/PlanarReachEasy-v1: *planar
NewtonPF/PlanarReachHard-v1: *planar
