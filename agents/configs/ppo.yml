# PPO on the planar reach tasks, in rl-baselines3-zoo's format (keyed by env id).
# Train: newtonpf train --algo ppo --env NewtonPF/PlanarReachEasy-v1 --seed 0 --out runs/ppo_easy
# or:    python -m rl_zoo3.train --algo ppo --env NewtonPF/PlanarReachEasy-v1 --gym-packages gym_newtonpf -conf agents/configs/ppo.yml
# About 1,000 env steps/s on the 2-core CI machine (benchmarks/train_throughput.py), so 3e6 steps take about 55 minutes.
NewtonPF/PlanarReach-v1: &planar
  policy: MultiInputPolicy
  n_timesteps: !!float 3e6
  n_envs: 2
  n_steps: 1024
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  # A start with sigma = 0.37 of the action range: random actions of the full range crash in 75-100 % of episodes.
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), log_std_init=-1.0)"

# On easy, a tenth of the range (sigma = 0.08): at sigma = 0.37 the exploration noise alone moves the tip about
# 5 cm per tick, more than twice the 2 cm success radius, and 2.7M steps never reached the goal (README).
NewtonPF/PlanarReachEasy-v1:
  <<: *planar
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), log_std_init=-2.5)"
NewtonPF/PlanarReachHard-v1: *planar
NewtonPF/PlanarReachSparse-v1: *planar
