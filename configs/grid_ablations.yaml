# What limits MAPPO from scratch: one change at a time to configs/mappo_challenge.yaml, on the
# challenge and the paper's 3-D task, one seed each (a screening; the grid's statistics need
# more), the budget and validation of configs/grid.yaml (uuv_marl.agents.grid).
# Reproduce: python scripts/train_grid.py --grid configs/grid_ablations.yaml \
#                --out runs/grid_ablations --workers 1
budget: 2000000
curve_points: 4
validation:
  episodes: 16
  seed: 10000
methods:
  mappo:                 # the grid's MAPPO: central critic, reward normalized, 4 m/s^2
    config: mappo_challenge
    seeds: 1
    authority: 4.0
  ippo:                  # critic input: the vehicle's own observation
    config: ippo_challenge
    seeds: 1
    authority: 4.0
  mappo_raw_reward:      # reward scale: no running normalization of the return
    config: mappo_challenge
    seeds: 1
    authority: 4.0
    set: ["algorithm.normalize_reward=false"]
  mappo_authority2:      # action scale: half the authority
    config: mappo_challenge
    seeds: 1
    authority: 2.0
  mappo_gamma99:         # horizon: gamma 0.99 (100 decisions = 10 s) instead of 0.97
    config: mappo_challenge
    seeds: 1
    authority: 4.0
    set: ["algorithm.hyperparameters.gamma=0.99"]
  mappo_repeat20:        # horizon: 0.2 s decisions instead of 0.1 s
    config: mappo_challenge
    seeds: 1
    authority: 4.0
    set: ["residual.action_repeat=20"]
  mappo_obs_norm:        # observation normalization: running mean and variance, clip 10
    config: mappo_challenge
    seeds: 1
    authority: 4.0
    set: ["algorithm.normalize_observation=true"]
  mappo_stagger:         # the copies' episodes spread over the horizon (configs/grid.yaml's)
    config: mappo_challenge
    seeds: 1
    authority: 4.0
    set: ["jax.stagger_starts=true"]
  mappo_stagger_obs_norm:  # both
    config: mappo_challenge
    seeds: 1
    authority: 4.0
    set: ["jax.stagger_starts=true", "algorithm.normalize_observation=true"]
  # the same axes on top of the staggered starts (the change that mattered), run on the paper's
  # 3-D task, where MAPPO stays worse than no control at all (102.9 m):
  #   python scripts/train_grid.py --grid configs/grid_ablations.yaml --tasks PaperFormation3D \
  #       --methods ippo_stagger mappo_stagger_raw_reward mappo_stagger_authority30 \
  #       mappo_stagger_gamma99 mappo_stagger_informed --out runs/grid_ablations
  ippo_stagger:          # critic input: the vehicle's own observation
    config: ippo_challenge
    seeds: 1
    authority: 4.0
    set: ["jax.stagger_starts=true"]
  mappo_stagger_raw_reward:  # reward scale: no running normalization of the return
    config: mappo_challenge
    seeds: 1
    authority: 4.0
    set: ["jax.stagger_starts=true", "algorithm.normalize_reward=false"]
  mappo_stagger_authority30:  # action scale: 30 m/s^2, the paper law's peak (alpha 0.5)
    config: mappo_challenge
    seeds: 1
    authority: 30.0
    set: ["jax.stagger_starts=true"]
  mappo_stagger_gamma99:  # horizon: gamma 0.99 (100 decisions = 10 s) instead of 0.97
    config: mappo_challenge
    seeds: 1
    authority: 4.0
    set: ["jax.stagger_starts=true", "algorithm.hyperparameters.gamma=0.99"]
  mappo_stagger_informed:  # information: every vehicle sees the leader (the task: 2 of 4)
    config: mappo_challenge
    seeds: 1
    authority: 4.0
    set: ["jax.stagger_starts=true", "env.overrides.graph.leader_access=[1,1,1,1]"]
  # the start: PaperFormation3D's vehicles start about 30 m from their slots (ChallengeCurrent's
  # within 2 m, where MAPPO learns); here the training episodes start anywhere within a cube
  # of half-width 30 m around the slots (near and far starts alike), scored on the task's own
  # far starts:
  #   python scripts/train_grid.py --grid configs/grid_ablations.yaml --tasks PaperFormation3D \
  #       --methods mappo_stagger_start30 mappo_stagger_start5 --out runs/grid_ablations
  mappo_stagger_start30:
    config: mappo_challenge
    seeds: 1
    authority: 4.0
    set: ["jax.stagger_starts=true", "env.overrides.initial.positions=random",
          "env.overrides.initial.spread=30.0"]
  mappo_stagger_start5:  # near starts only: does it learn the formation at all from there?
    config: mappo_challenge
    seeds: 1
    authority: 4.0
    set: ["jax.stagger_starts=true", "env.overrides.initial.positions=random",
          "env.overrides.initial.spread=5.0"]
  # the start is not it: from within 5 m of the slots the run is as far off (74.6 m on its own
  # validation episodes after 2M decisions), but its curve still falls (239 -> 75 m). So:
  # ten times the grid's budget, the sample count 15 minutes of the 2 quiet cores give
  mappo_stagger_20m:
    config: mappo_challenge
    seeds: 2
    authority: 4.0
    set: ["jax.stagger_starts=true", "algorithm.total_timesteps=20000000",
          "eval.every=2500000", "logging.checkpoint_every=2500000"]
  mappo_stagger_40m:      # the 20M run continued to 40M (total_timesteps may change on
    config: mappo_challenge  # --resume; the learning rate is constant, so a resumed run is
    seeds: 1                 # the fresh 40M run's first 20M, bit for bit)
    authority: 4.0
    set: ["jax.stagger_starts=true", "algorithm.total_timesteps=40000000",
          "eval.every=2500000", "logging.checkpoint_every=2500000"]
  # collisions: MAPPO at the grid's budget collides in 62 % of ChallengeCurrent's held-out
  # episodes (the grid's mappo cell, safety 0.375; the law 1.000). The reward's safety terms,
  # ten times each (configs/mappo_challenge.yaml: proximity 2, collision 10), one at a time,
  # and the proximity hinge fifty times (the unchanged config is mappo_stagger above):
  #   python scripts/train_grid.py --grid configs/grid_ablations.yaml --tasks ChallengeCurrent \
  #       --methods mappo_stagger_proximity20 mappo_stagger_proximity100 \
  #       mappo_stagger_collision100 --out docs/results/mappo_ablations/cells
  mappo_stagger_proximity20:  # the hinge inside the safety radius: w_p 2 -> 20
    config: mappo_challenge
    seeds: 1
    authority: 4.0
    set: ["jax.stagger_starts=true", "env.overrides.reward.proximity=20.0"]
  mappo_stagger_proximity100:  # the hinge, fifty times: w_p 100
    config: mappo_challenge
    seeds: 1
    authority: 4.0
    set: ["jax.stagger_starts=true", "env.overrides.reward.proximity=100.0"]
  mappo_stagger_collision100:  # each pair in contact: w_c 10 -> 100
    config: mappo_challenge
    seeds: 1
    authority: 4.0
    set: ["jax.stagger_starts=true", "env.overrides.reward.collision=100.0"]
tasks:
  ChallengeCurrent-v0: {law: sto_apf}
  PaperFormation3D-v0: {law: smdo_apf}
