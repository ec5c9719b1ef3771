# PPO on end-effector actions with four null-space shape modes (gym_newtonpf/end_effector_action.py,
# EndEffectorShapeAction): a (6,) action, a 2-D tip displacement and four bending modes that leave the tip still,
# resolved to joint steps by damped least squares. No expert data: the wrapper is the arm's kinematics only.
# In rl-baselines3-zoo's format (keyed by env id).
# Train: newtonpf train --algo ppo_ee_shape --env NewtonPF/PlanarReachEasy-v1 --seed 0 --out runs/ppo_ee_shape_easy
# (pretrained:ppo-ee-shape-easy trained behind the filter: add --safety-filter --steps 2000000 --eval-freq 100000)
NewtonPF/PlanarReach-v1: &planar
  policy: MultiInputPolicy
  env_wrapper: gym_newtonpf.end_effector_action.EndEffectorShapeAction
  n_timesteps: !!float 1e6
  n_envs: 2
  n_steps: 1024
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  # sigma = 0.37 of a unit action: about 7 mm of tip noise per tick, a third of the 2 cm success radius, and a
  # bend of 0.37 of the joint bound per mode.
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), log_std_init=-1.0)"

NewtonPF/PlanarReachEasy-v1: *planar
NewtonPF/PlanarReachHard-v1: *planar
