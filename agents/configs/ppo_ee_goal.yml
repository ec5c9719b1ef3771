# PPO correcting a script that heads the tip straight for the goal (gym_newtonpf/end_effector_action.py,
# EndEffectorShapeTowardGoal): a (6,) action, a 2-D tip displacement added to the script's step and four bending
# modes that leave the tip still, resolved to joint steps by damped least squares. No expert data: the script knows
# the goal and the arm's kinematics, nothing of the obstacles.
# In rl-baselines3-zoo's format (keyed by env id).
# Train: newtonpf train --algo ppo_ee_goal --env NewtonPF/PlanarReachEasy-v1 --seed 0 --safety-filter --out runs/ppo_ee_goal_easy
NewtonPF/PlanarReachEasy-v1: &planar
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

# Medium: the learning rate falls linearly to 0 over the run. At a constant 3e-4, behind the projecting filter, the
# validation success of two of three seeds peaked at 300,000 steps and then fell by 18 and 32 points. Falling, with
# validation on 100 scenes (--eval-episodes 100) and the checkpoint reselected (newtonpf reselect), seeds 0 to 2
# reached 72.9, 65.8 and 60.8 % of the test scenes: +5.9, +4.7 and -0.7 points against the constant rate's same seeds
# reselected, +3.3 on average (README, "A falling learning rate, and the checkpoint chosen on more scenes"). On hard
# the same three seeds gave +11.5, -1.7 and -7.3 points (+0.8), so hard keeps the constant rate, as easy does.
NewtonPF/PlanarReach-v1:
  <<: *planar
  learning_rate: lin_3e-4
NewtonPF/PlanarReachHard-v1: *planar
