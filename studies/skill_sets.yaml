# Which skills matter? HERLASE with the skill sets of the paper's sensitivity experiment:
# K1 = {transit, grasp, transfer}, K2 = {grasp, transfer}, K3 = {transit, transfer}.
# Every set is tried once (grid); run it on Put A inside B with run.env=workbench/PutAInsideB-v0.
name: skill_sets
description: HERLASE on Pick and Move with skill sets K1, K2, K3
run:
  env: workbench/PickAndMove-v0
  method: herlase
  train:
    epochs: 25
    her: {strategy: future, replay_k: 4}
seeds: [0, 1]
library: paper
space:
  skill_set: {type: categorical, choices: [K1, K2, K3]}
objective: {metric: auc}
sampler: {name: grid}
pruner: {name: none}
n_trials: 3
