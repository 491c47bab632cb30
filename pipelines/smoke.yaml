# Every stage at a tiny budget: checks an install in a couple of minutes.
# Copy this file and edit it, or override keys on the command line:
#   workbench run-pipeline smoke train.epochs=3 seeds=[0,1]
experiment: smoke
tasks: [FetchReach-v4]
methods: [her]
seeds: [0]
train:
  epochs: 3
  eval_episodes: 10
