# One policy for any fleet size (issue 22): a residual on top of the paper's law (SMDO + APF)
# whose policy is a DeepSets network over the neighbour slots (agents/set_policy.py), trained
# with 8 vehicles and 6 slots by the compiled JAX trainer, then run unchanged on Fleet16-v0
# and on 32 and 64 vehicles (scripts/eval_fleet_sizes.py). The scenario is Fleet16's at half
# the size: formation_3d, a square grid at 1.5 m spacing, Fleet16's graph preset (a fixed
# random geometric graph, radius 0.6, seed 0: at 8 vehicles mean degree 4.75, max 6) where
# only vehicle 0 receives the leader, Fleet16's 30 s horizon and randomization.
# max_neighbors 6 of the 7 others: the law reads its links from the slots (linked vehicles
# first), and 6 slots hold every link of every vehicle of this graph.
# Reproduce: python scripts/train_residual.py --config configs/residual_deepsets.yaml
#            python scripts/eval_fleet_sizes.py --model runs/residual_deepsets/seed0/model.npz
trainer: jax
jax:
  dtype: float32
  stagger_starts: true          # the copies' episodes spread over the horizon (as the grid)
env:
  config: formation_3d
  overrides:
    n_vehicles: 8
    max_cycles: 3000            # Fleet16-v0's horizon (30 s)
    formation: {offsets: square, scale: 1.5}
    graph: {adjacency: random_geometric, radius: 0.6, seed: 0, leader_access: first}
    observation: {max_neighbors: 6}
    reward: {proximity: 2.0, termination: 1.0}  # as configs/residual_ppo_jax.yaml
residual:
  alpha: 0.04                   # 2 m/s^2 of tau_max 50, the grid's residual authority (the
                                # challenge's 0.5 x 4); 0.5 here would be 25 m/s^2
  augment: true
  action_repeat: 20             # 0.2 s decisions, as configs/residual_ppo_jax.yaml
  variant: smdo_apf
algorithm:
  name: ppo
  policy: deepsets              # mlp | deepsets (agents/set_policy.py)
  set_arch:
    phi: [64]                   # per-slot network (tanh): 64 features per slot
    rho: [64, 64]               # on [own entries, masked mean of the valid slots' features]
    pool: mean                  # mean | mean_sum
  total_timesteps: 4000000      # vehicle decisions: a sample budget, not a wall-clock one,
  max_wall_minutes: null        # so the run is the same on a loaded machine
  copies: 128                   # 128 x 8 = 1024 samples per decision
  net_arch: [64, 64]            # unused by deepsets with the local critic (the central
                                # critic's MLP)
  log_std_init: -1.5
  normalize_reward: true
  hyperparameters:
    learning_rate: 0.001
    n_steps: 16                 # 16 x 1024 = 16384 samples per update
    batch_size: 2048
    n_epochs: 10
    gamma: 0.95
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.0
    max_grad_norm: 0.5
eval:
  episodes: 32
  seed: 10000
  every: 1000000               # four points of the learning curve
  init_noise: 1.0               # Fleet16-v0's randomization
  current_sigma: 0.1
  band: 1.0
  after: 5.0
logging:
  run_dir: runs/residual_deepsets/seed0
  checkpoint_every: 5000000
  tensorboard: true
  progress_bar: true
seed: 0
