# PPO correcting a script that heads the tip straight for the goal (gym_newtonpf/end_effector_action.py,
# EndEffectorShapeTowardGoal): a (6,) action, a 2-D tip displacement added to the script's step and four bending
# modes that leave the tip still, resolved to joint steps by damped least squares. No expert data: the script knows
# the goal and the arm's kinematics, nothing of the obstacles.
# In rl-baselines3-zoo's format (keyed by env id).
# Train: newtonpf train --algo ppo_ee_goal --env NewtonPF/PlanarReachEasy-v1 --seed 0 --safety-filter --out runs/ppo_ee_goal_easy
NewtonPF/PlanarReach-v1: &planar
  policy: MultiInputPolicy
  env_wrapper: gym_newtonpf.end_effector_action.EndEffectorShapeTowardGoal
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
  # sigma = 0.37 of a unit action: about 7 mm of tip noise per tick on the script's 2 cm, and a bend of 0.37 of
  # the joint bound per mode.
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), log_std_init=-1.0)"

NewtonPF/PlanarReachEasy-v1: *planar
NewtonPF/PlanarReachHard-v1: *planar
