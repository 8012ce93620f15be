env:
  config: paper_3d
  overrides:
    tau_max: 1.5
    max_cycles: 3000
    reward:
      proximity: 2.0
      termination: 1.0
residual:
  alpha: 1.0
  augment: false
  action_repeat: 10
  variant: null
  safety_filter: false
  sensing_radius: null
algorithm:
  name: ppo
  total_timesteps: 2000000
  copies: 256
  hyperparameters:
    learning_rate: 0.001
    n_steps: 16
    batch_size: 2048
    n_epochs: 10
    gamma: 0.97
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.0
    max_grad_norm: 0.5
  net_arch:
  - 64
  - 64
  log_std_init: -0.5
  normalize_reward: true
  max_wall_minutes: null
  critic: local
  reward: own
eval:
  episodes: 16
  seed: 10000
  every: 500000
  init_noise: 1.0
  current_sigma: 0.1
  band: 1.0
  after: 5.0
logging:
  run_dir: /work/wt-s12/docs/learned/cells/Saturation-v0/ippo/seed2
  checkpoint_every: 500000
  tensorboard: false
  progress_bar: false
seed: 2
torch_threads: 1
trainer: jax
jax:
  dtype: float32
  devices: 1
  stagger_starts: true
