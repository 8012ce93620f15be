env:
  config: challenge_current
  overrides:
    reward:
      proximity: 2.0
residual:
  alpha: 0.5
  augment: true
  action_repeat: 20
  variant: smdo_apf
algorithm:
  name: ppo
  total_timesteps: 3000000
  copies: 16
  hyperparameters:
    learning_rate: 0.001
    n_steps: 64
    batch_size: 1024
    n_epochs: 10
    gamma: 0.95
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.0
    max_grad_norm: 0.5
  net_arch:
  - 64
  - 64
  log_std_init: -1.5
  normalize_reward: true
  max_wall_minutes: 14.0
eval:
  episodes: 32
  seed: 10000
  every: 100000
  init_noise: 1.0
  current_sigma: 0.1
  band: 1.0
  after: 5.0
logging:
  run_dir: runs/residual_ppo/seed1
  checkpoint_every: 100000
  tensorboard: true
  progress_bar: true
seed: 1
torch_threads: 1
