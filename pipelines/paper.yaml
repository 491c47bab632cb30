# The paper's experiments (CoRL 2018, "Model Learning for Look-ahead Exploration in Continuous
# Control"). Copy this file and edit it, or override keys on the command line, e.g.
#   workbench skills fit paper skills.collect.records=5000
experiment: paper
tasks:
  - workbench/PickAndMove-v0
  - workbench/PutAInsideB-v0
  - workbench/StackAOnB-v0
  - workbench/TakeAOutOfB-v0
methods: [her]
seeds: [0, 1, 2, 3, 4]
skill_sets: [K1]
train:
  epochs: 50
# The skill library every skill-based method shares: the skills are trained with 'future'
# relabelling (replay_k 4); with the paper's 'final' strategy grasp and transfer stay near 0
# success for 15-40 epochs (docs/benchmarks.md).
skills:
  seed: 0
  epochs: {transit: 60, grasp: 40, transfer: 30}
  train:
    her: {strategy: future, replay_k: 4}
  final_eval_episodes: 100
  collect:
    records: 20000
