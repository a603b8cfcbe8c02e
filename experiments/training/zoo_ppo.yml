# RL Baselines3 Zoo hyperparameters of the shipped estimate policy (controllers/policies/ppo_cartdock.*):
# the same env, wrappers and PPO settings as its `cartdock train` command (controllers/policies/README.md).
#   python -m rl_zoo3.train --algo ppo --env CartDock-v2 --gym-packages dock_env \
#       --conf-file experiments/training/zoo_ppo.yml --seed 2 --eval-freq -1 --num-threads 1 -f results/zoo
# The wrapper's keys are TrainConfig fields (experiments/training/config.py); experiments/training/zoo.py
# says what differs from `cartdock train` (logging, checkpoints, the Zoo's evaluation).
CartDock-v2:
  env_wrapper:
    - experiments.training.zoo.CartDockTraining:
        curriculum: false
        reward: ["time_penalty=0.1"]
        residual: [1.0, 0.0]
        residual_base: ["v_max=0.4", "slow_distance=0.25", "align_distance=0.8"]
        randomize: ["robot.motor_lag=0.02:0.2", "robot.odom_scale_bias=-0.04:0.04", "robot.odom_v_sigma=0:0.01",
                    "robot.accel_max=0.35:0.6", "robot.mass=40:90", "episode.start_distance=1.0:1.8"]
  normalize: true
  n_envs: 8
  n_timesteps: !!float 2e5
  policy: "MlpPolicy"
  n_steps: 256
  batch_size: 512
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  learning_rate: !!float 1e-3
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh, log_std_init=-0.5)"
