# How much does model error hurt? HERLASE on Put A inside B with the container's walls as the
# skills were modelled, and with one wall too high to pass over, which the skill models (fitted
# on Pick and Move, grasp and transfer scenes) have never seen (paper section 4, figure 5).
name: model_error
description: HERLASE on Put A inside B, normal against high wall
run:
  env: workbench/PutAInsideB-v0
  method: herlase
  train:
    epochs: 25
    her: {strategy: future, replay_k: 4}
seeds: [0, 1]
library: paper
space:
  env: {type: categorical, choices: [workbench/PutAInsideB-v0, workbench/PutAInsideBHighWall-v0]}
objective: {metric: auc}
sampler: {name: grid}
pruner: {name: none}
n_trials: 2
