# The learned leaderboard: every method trained on every task, several seeds each, one sample
# budget for all (scripts/train_grid.py; the grid, its cells and the statistics:
# uuv_marl.agents.grid, docs/LEARNED.md).
#
# A cell (task, method, seed) is the method's training config (configs/<method config>.yaml)
# with the task's scenario (its config, overrides, horizon and randomization), the task's base
# law under the residual, the learner's authority set from the task's tau_max, the budget
# below and its own run folder. It is trained, then scored on the task's own held-out
# episodes (uuv_marl.tasks: the leaderboard's seeds, disjoint from the training copies and
# from the in-training validation seeds below).
#
# Reproduce: python scripts/train_grid.py            (the whole grid, resumable)
budget: 2000000          # vehicle decisions (timesteps) per run, the same for every task and
                         # method: about 1.5 min of 2 quiet cores on a 4-vehicle task
curve_points: 4          # in-training evaluations (the learning curves), evenly spaced
validation:
  episodes: 16           # episodes of each in-training evaluation
  seed: 10000            # their held-out seeds: SeedSequence(10000), not a task's
methods:
  residual:              # PPO on top of the task's best analytical law
    config: residual_ppo_jax
    seeds: 5
    authority: 2.0       # m/s^2: alpha = min(1, authority / max tau_max) (challenge: 0.5)
    set: ["jax.stagger_starts=true"]  # the copies' episodes spread over the horizon, so
                         # every rollout holds every phase of an episode (without it they run
                         # in step and PPO made the residual worse: configs/grid_synchronized.yaml)
  mappo:                 # from scratch, centralized critic
    config: mappo_challenge
    seeds: 3
    authority: 4.0       # m/s^2 (challenge: alpha 1)
    set: ["jax.stagger_starts=true"]
  ippo:                  # from scratch, local critic
    config: ippo_challenge
    seeds: 3
    authority: 4.0
    set: ["jax.stagger_starts=true"]
# The residual's base law per task: the task's top-ranked analytical variant without the
# safety filter on docs/LEADERBOARD.md (the JAX trainer trains without the filter; the
# trained residual is also scored behind it). tests/test_grid.py checks these against
# docs/leaderboard/leaderboard.json.
tasks:
  PaperFormation3D-v0: {law: smdo_apf}
  PaperFormation2D-v0: {law: smdo_apf}
  ChallengeCurrent-v0: {law: sto_apf}
  ChallengeCurrentStrong-v0: {law: ndo_apf}
  CurrentBeyondGain-v0: {law: ndo_apf}
  Saturation-v0: {law: sto_apf}
  ManoeuvringLeader-v0: {law: ndo_apf}
  Fleet16-v0: {law: smdo_apf}
  MessageLoss30-v0: {law: smdo_apf}
  BurstyLoss-v0: {law: smdo_apf}
  MessageDelay-v0: {law: smdo_apf}
  NoisyNavigation-v0: {law: smdo_apf}
  Fleet16RangeLimited-v0: {law: smdo_apf}
  ObstacleField-v0: {law: smdo_apf}
  HeterogeneousFleet-v1: {law: sto_apf}
  NonlinearBlueROV2-v0: {law: smdo_apf}
  HeterogeneousBlueROV2-v0: {law: smdo_apf}
