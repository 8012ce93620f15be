# Residual PPO on top of the paper's law (SMDO + APF) in the challenge scenario.
# Read by scripts/train_residual.py (agents/config.py: strict; every key below is required
# unless marked optional). Reproduce: python scripts/train_residual.py --config configs/residual_ppo.yaml
env:
  config: challenge_current     # bundled name or YAML path (configs/challenge_current.yaml)
  overrides:                    # optional: top-level keys / section keys of the scenario
    reward: {proximity: 2.0}    # shaping: a hinge penalty inside r_s (BENCHMARKS.md: it did
                                # not remove the rare collisions, 2/1/6 in 256 episodes vs 1/2/4)
residual:
  alpha: 0.5                    # tau = sat(tau_base + alpha * tau_max * a), a in [-1, 1]^D
  augment: true                 # learner also sees the baseline's action and SMDO estimate
  action_repeat: 20             # learner decides every 20 physics steps (0.2 s): a held
                                # residual moves the error enough to be credited (k=5 did not learn)
  variant: smdo_apf             # the paper's law (uuv_marl.baselines.controllers.VARIANTS)
algorithm:
  name: ppo                     # ppo | sac
  total_timesteps: 3000000      # sub-env decisions (copies x vehicles x decisions)
  max_wall_minutes: 14          # budget guard: stop, evaluate and save after 14 min
  copies: 16                    # batched fleets: 16 x 4 vehicles = 64 SB3 sub-envs
  net_arch: [64, 64]
  log_std_init: -1.5            # initial exploration std 0.22 (in residual units)
  normalize_reward: true        # VecNormalize on rewards only (observations are O(1) SI)
  hyperparameters:              # passed to stable_baselines3.PPO
    learning_rate: 0.001
    n_steps: 64                 # 64 x 64 sub-envs = 4096 samples per update
    batch_size: 1024
    n_epochs: 10
    gamma: 0.95                 # horizon ~20 decisions = 4 s
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.0
    max_grad_norm: 0.5
eval:
  episodes: 32                  # held-out copies (disjoint seed streams from training)
  seed: 10000
  every: 100000                 # timesteps between evaluations (learning curve points)
  init_noise: 1.0               # as scripts/eval_baseline.py --episodes (defaults)
  current_sigma: 0.1
  band: 1.0
  after: 5.0                    # s: estimation error scored after this time
logging:
  run_dir: runs/residual_ppo/seed0
  checkpoint_every: 100000
  tensorboard: true
  progress_bar: true
seed: 0
torch_threads: 1
