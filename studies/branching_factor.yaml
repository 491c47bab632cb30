# How much does look-ahead buy as the tree grows? HERLASE on Pick and Move over the branching
# factor B and the tree height H (paper: B = 5, 10, 15 at H = 3; the cost of a plan grows as
# B^H, see `workbench bench search`). Copy and edit, or override keys:
#   workbench study run branching_factor n_trials=6 run.train.epochs=10 --jobs 2
name: branching_factor
description: HERLASE on Pick and Move, branching factor B and tree height H
run:
  env: workbench/PickAndMove-v0
  method: herlase
  train:
    epochs: 15
    her: {strategy: future, replay_k: 4}
seeds: [0, 1]
library: paper
space:
  lookahead.search.branching_factor: {type: int, low: 2, high: 15}
  lookahead.search.max_height: {type: int, low: 1, high: 4}
objective: {metric: auc}
sampler: {name: tpe, seed: 0}
pruner: {name: median, startup_trials: 3, warmup_epochs: 5}
n_trials: 20
