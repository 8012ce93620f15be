# MAPPO from scratch on the challenge scenario: no analytical law underneath (residual.variant
# null: a zero base, alpha 1, so the learner's action is the whole control tau = alpha *
# tau_max * clip(a, -1, 1)); one policy shared by the vehicles acting on their own
# observations, and a centralized critic on the global state (the PettingZoo env's state():
# positions, velocities, controls of all vehicles, leader position and velocity) giving one
# value per vehicle (algorithm.critic: central). Everything else as configs/ippo_challenge.yaml
# (scenario, reward and held-out evaluation those of configs/residual_ppo_jax.yaml;
# baseline.json holds the paper's law smdo_apf on the same held-out copies).
# Reproduce: python scripts/train_residual.py --config configs/mappo_challenge.yaml
trainer: jax
jax:
  dtype: float32
env:
  config: challenge_current
  overrides:
    reward: {proximity: 2.0, termination: 1.0}  # as configs/residual_ppo_jax.yaml
residual:
  variant: null                 # from scratch: zero base controller
  alpha: 1.0                    # from scratch: 0 < alpha <= 1 (the learner's authority)
  augment: false                # required with variant null
  action_repeat: 10             # 0.1 s decisions
algorithm:
  name: ppo
  critic: central               # MAPPO (local: IPPO, configs/ippo_challenge.yaml)
  total_timesteps: 200000000    # vehicle decisions; the wall guard below ends the run
  max_wall_minutes: 5           # budget guard: stop, evaluate and save after 5 min
  copies: 256
  net_arch: [64, 64]
  log_std_init: -0.5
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
  episodes: 32                  # the held-out set of configs/residual_ppo_jax.yaml
  seed: 10000
  every: 500000
  init_noise: 1.0
  current_sigma: 0.1
  band: 1.0
  after: 5.0
logging:
  run_dir: runs/mappo_challenge/seed0
  checkpoint_every: 5000000
  tensorboard: true
  progress_bar: true
seed: 0
