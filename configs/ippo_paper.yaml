# IPPO from scratch on the paper's 3-D scenario (paper_3d, randomized as the held-out set): no
# analytical law underneath (residual.variant null: a zero base, so the learner's action is the
# whole control tau = alpha * tau_max * clip(a, -1, 1), alpha 0.1 here: tau_max is 60 m/s^2 in
# paper_3d, so the learner has 6 m/s^2 of authority, about the challenge's 4, and explores with
# std e^-1 x 6 = 2.2 m/s^2, about the challenge's 2.4; with alpha 1, where a normalized action
# of 0.01 is already 0.6 m/s^2, IPPO and MAPPO diverged: BENCHMARKS.md); one policy shared by
# the vehicles, each acting and valued on its own observation (algorithm.critic: local).
# Trained by the compiled JAX trainer (agents/jax_train.py); the held-out evaluation is
# configs/residual_ppo_jax.yaml's on this scenario (baseline.json holds the paper's law
# smdo_apf on the same held-out copies).
# Reproduce: python scripts/train_residual.py --config configs/ippo_paper.yaml
trainer: jax
jax:
  dtype: float32
env:
  config: paper_3d
residual:
  variant: null                 # from scratch: zero base controller
  alpha: 0.1                    # from scratch: 0 < alpha <= 1 (the learner's authority)
  augment: false                # required with variant null
  action_repeat: 10             # 0.1 s decisions
algorithm:
  name: ppo
  critic: local                 # IPPO (central: MAPPO, configs/mappo_paper.yaml)
  total_timesteps: 200000000    # vehicle decisions; the wall guard below ends the run
  max_wall_minutes: 5           # budget guard: stop, evaluate and save after 5 min
  copies: 256
  net_arch: [64, 64]
  log_std_init: -1.0            # std e^-1 x 0.1 x 60 = 2.2 m/s^2 (challenge: 0.61 x 4 = 2.4)
  normalize_reward: true
  hyperparameters:
    learning_rate: 0.001
    n_steps: 16                 # 16 x 1024 = 16384 samples per update
    batch_size: 2048
    n_epochs: 10
    gamma: 0.97
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.0
    max_grad_norm: 0.5
eval:
  episodes: 32                  # held-out episodes (30 s each)
  seed: 10000
  every: 500000
  init_noise: 1.0
  current_sigma: 0.1
  band: 1.0
  after: 5.0
logging:
  run_dir: runs/ippo_paper/seed0
  checkpoint_every: 5000000
  tensorboard: true
  progress_bar: true
seed: 0
