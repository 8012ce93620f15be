# Why the residual loses to its law on the lossy-communication tasks: one change at a time to
# the grid's residual (configs/residual_ppo_jax.yaml under configs/grid.yaml's budget and
# validation), one seed each (a screening; the grid's statistics need more). On
# MessageLoss30 the grid's residual earns less reward than the zero residual in its own
# training env (-61.3 against -52.1 per decision, float32 and float64 alike), so the loss is
# the optimizer's, not a training/evaluation mismatch.
# Reproduce: python scripts/train_grid.py --grid configs/grid_residual_screen.yaml \
#                --out runs/grid_residual_screen
budget: 2000000
curve_points: 4
validation:
  episodes: 16
  seed: 10000
methods:
  residual:              # the grid's residual: lr 1e-3, 10 epochs, gamma 0.95
    config: residual_ppo_jax
    seeds: 1
    authority: 2.0
  residual_lr3e4:        # step size: lr 3e-4
    config: residual_ppo_jax
    seeds: 1
    authority: 2.0
    set: ["algorithm.hyperparameters.learning_rate=0.0003"]
  residual_epochs4:      # updates per batch: 4 epochs instead of 10
    config: residual_ppo_jax
    seeds: 1
    authority: 2.0
    set: ["algorithm.hyperparameters.n_epochs=4"]
  residual_gamma99:      # horizon: gamma 0.99 (100 decisions = 20 s) instead of 0.95 (4 s)
    config: residual_ppo_jax
    seeds: 1
    authority: 2.0
    set: ["algorithm.hyperparameters.gamma=0.99"]
  residual_team:         # objective: every vehicle learns from the fleet's mean reward
    config: residual_ppo_jax
    seeds: 1
    authority: 2.0
    set: ["algorithm.reward=team"]
tasks:
  MessageLoss30-v0: {law: smdo_apf}
  BurstyLoss-v0: {law: smdo_apf}
  NonlinearBlueROV2-v0: {law: smdo_apf}
