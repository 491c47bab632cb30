# Every stage at a tiny budget: checks an install in a few minutes (the numbers it produces
# mean nothing). Copy this file and edit it, or override keys on the command line:
#   workbench run-pipeline smoke train.epochs=3 seeds=[0,1]
experiment: smoke
tasks: [workbench/PickAndMove-v0]
methods: [her, her_paramnoise, pas, her_pas, herlase]
seeds: [0]
skill_sets: [K1]
experiments:  # a further grid with a figure of its own, as the paper profile's skill-set one
  skill_sets: {tasks: [workbench/PickAndMove-v0], methods: [herlase], skill_sets: [K1, K3]}
timing: {branching_factors: [3], episodes: 1}
train:
  epochs: 2
  episodes_per_epoch: 4
  cycles: 4
  updates_per_cycle: 10
  eval_episodes: 4
lookahead:
  search: {branching_factor: 3, max_height: 2}
skills:
  epochs: {transit: 1, grasp: 1, transfer: 1}
  train:
    episodes_per_epoch: 4
    cycles: 4
    updates_per_cycle: 10
    eval_episodes: 4
    her: {strategy: future, replay_k: 4}
  final_eval_episodes: 4
  collect: {records: 48, n_envs: 8}
  models:
    successor_hidden: [64, 64]
    success_hidden: [16]
    max_epochs: 3
