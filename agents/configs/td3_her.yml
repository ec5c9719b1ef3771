# TD3 with hindsight experience replay (HER) on the planar reach tasks, in rl-baselines3-zoo's format (keyed by env id).
NewtonPF/PlanarReach-v1: &planar
  policy: MultiInputPolicy
  n_timesteps: !!float 5e5
  n_envs: 2
  buffer_size: 500000
  learning_starts: 10000
  batch_size: 256
  learning_rate: !!float 1e-3
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  noise_type: normal
  noise_std: 0.1
  # HER relabels goals with env.compute_reward, which needs the infos: copy_info_dict.
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: "dict(n_sampled_goal=4, goal_selection_strategy='future', copy_info_dict=True)"
  policy_kwargs: "dict(net_arch=[256, 256])"

NewtonPF/PlanarReachEasy-v1: *planar
NewtonPF/PlanarReachHard-v1: *planar
NewtonPF/PlanarReachSparse-v1: *planar
