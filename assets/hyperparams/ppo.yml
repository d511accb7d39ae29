# PPO (stable-baselines3) per task id, as rl-baselines3-zoo keeps them: the policy, the budget, the envs,
# env_kwargs for gym.make, then PPO's own keyword arguments. profiles.<obs> overrides keys for one profile.
LTWarehouse-PointNav-v0:
  obs: scan
  policy: MlpPolicy
  n_timesteps: 400000
  n_envs: 2
  n_steps: 512
  batch_size: 128
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: 0.0003
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: {net_arch: [128, 128]}
  profiles:
    # the scan remembers 3 s of obstacles all around, the state holds the map pose; a narrower first action noise
    # (std e^-1 on actions in [-1, 1]): chosen on training seeds 0..49, BENCHMARKS.md "Learning"
    scan:
      env_kwargs: {observation: {scan_memory: 30, map_pose: true}}
      policy_kwargs: {net_arch: [128, 128], log_std_init: -1.0}
    depth:
      policy: MultiInputPolicy
      n_steps: 256
      batch_size: 64
      n_epochs: 4
    rgbd:
      policy: MultiInputPolicy
      n_steps: 256
      batch_size: 64
      n_epochs: 4
      env_kwargs: {width: 64, height: 48}

LTWarehouse-Patrol-v0:
  obs: scan
  policy: MlpPolicy
  n_timesteps: 400000
  n_envs: 2
  n_steps: 1024
  batch_size: 256
  n_epochs: 10
  gamma: 0.995
  learning_rate: 0.0003
  ent_coef: 0.0
  policy_kwargs: {net_arch: [128, 128]}

LTWarehouse-ChangeFind-v0:
  obs: scan
  policy: MlpPolicy
  n_timesteps: 400000
  n_envs: 2
  n_steps: 1024
  batch_size: 256
  n_epochs: 10
  gamma: 0.995
  learning_rate: 0.0003
  ent_coef: 0.0
  policy_kwargs: {net_arch: [128, 128]}

LTWarehouse-v0:
  obs: state
  policy: MlpPolicy
  n_timesteps: 100000
  n_envs: 2
  n_steps: 1024
  batch_size: 256
  policy_kwargs: {net_arch: [64, 64]}
