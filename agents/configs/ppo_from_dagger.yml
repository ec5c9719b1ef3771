# PPO fine-tuning the DAgger learner (newtonpf train --algo ppo_from_dagger --init runs/dagger/best_model.zip),
# in rl-baselines3-zoo's format. policy_kwargs and env_kwargs must build dagger.yml's network and observation, whose
# weights (input standardisation included) are loaded; the extractor is named through importlib, as the zoo's eval
# knows no class of ours.
NewtonPF/PlanarReach-v1: &planar
  policy: MultiInputPolicy
  n_timesteps: !!float 2e6
  n_envs: 2
  n_steps: 1024
  batch_size: 256
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  # Small steps and clipping: the policy starts good and its critic starts untrained.
  learning_rate: !!float 3e-5
  clip_range: 0.1
  ent_coef: 0.0
  env_kwargs: {gap_rows: true}
  policy_kwargs: "dict(features_extractor_class=importlib.import_module('agents.features').StandardizedExtractor, net_arch=dict(pi=[256, 256, 256], vf=[256, 256]), log_std_init=-2.0)"

NewtonPF/PlanarReachEasy-v1: *planar
NewtonPF/PlanarReachHard-v1: *planar
