# Residual PPO on top of the paper's law (SMDO + APF) in the challenge scenario, trained by the
# compiled JAX trainer (agents/jax_train.py): env, base controller, rollout, GAE and update in
# one jitted program per PPO iteration over many copies. The scenario, residual and held-out
# evaluation are those of configs/residual_ppo.yaml (SB3), so the numbers compare.
# Reproduce: python scripts/train_residual.py --config configs/residual_ppo_jax.yaml
trainer: jax                    # sb3 | jax
jax:
  dtype: float32                # physics + base controller in training (evaluation: numpy f64)
env:
  config: challenge_current
  overrides:
    reward: {proximity: 2.0, termination: 1.0}  # as configs/residual_ppo.yaml; termination:
                                # the error held when an episode ends early (RewardConfig)
residual:
  alpha: 0.5
  augment: true
  action_repeat: 20             # 0.2 s decisions (k=5 did not learn with SB3)
  variant: smdo_apf
algorithm:
  name: ppo                     # the JAX trainer implements PPO only
  total_timesteps: 200000000    # vehicle decisions; the wall guard below ends the run
  max_wall_minutes: 3           # budget guard: stop, evaluate and save after 3 min
  copies: 256                   # fleets stepped at once: 256 x 4 = 1024 samples per decision
  net_arch: [64, 64]
  log_std_init: -1.5
  normalize_reward: true
  hyperparameters:              # SB3's names and meanings (agents/jax_ppo.py)
    learning_rate: 0.001
    n_steps: 16                 # 16 x 1024 = 16384 samples per update
    batch_size: 2048            # 8 minibatches
    n_epochs: 10                # 80 gradient steps per update (512 copies, 4 epochs of 8192:
                                # no gain within 3 min, BENCHMARKS.md)
    gamma: 0.95
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.0
    max_grad_norm: 0.5
eval:
  episodes: 32                  # the held-out set of configs/residual_ppo.yaml
  seed: 10000
  every: 1000000
  init_noise: 1.0
  current_sigma: 0.1
  band: 1.0
  after: 5.0
logging:
  run_dir: runs/residual_ppo_jax/seed0
  checkpoint_every: 5000000
  tensorboard: true
  progress_bar: true
seed: 0
