# Tuning the task learner: DDPG + HER's learning rates, exploration noise and relabelling
# ratio on Pick and Move (the HER baseline's numbers are the paper's; this asks how far from
# tuned they are).
name: tune_her
description: DDPG + HER on Pick and Move, learning rates, noise and replay_k
run:
  env: workbench/PickAndMove-v0
  method: her
  train:
    epochs: 15
    her: {strategy: future, replay_k: 4}
seeds: [0, 1]
space:
  train.ddpg.actor_lr: {type: float, low: 1.0e-4, high: 3.0e-3, log: true}
  train.ddpg.critic_lr: {type: float, low: 1.0e-4, high: 3.0e-3, log: true}
  train.noise.noise_std: {type: float, low: 0.05, high: 0.4}
  train.noise.random_eps: {type: float, low: 0.0, high: 0.5}
  train.her.replay_k: {type: int, low: 1, high: 8}
objective: {metric: auc}
sampler: {name: tpe, seed: 0}
pruner: {name: median, startup_trials: 5, warmup_epochs: 5}
n_trials: 40
