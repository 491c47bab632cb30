# A profile that uses the plug-in's method and task (run with the plug-in installed):
#   workbench run-pipeline tests/plugin_example/her-random.yaml
experiment: her-random
tasks: [her_random_plugin/PickAndMoveHigh-v0]
methods: [her, her_random]
seeds: [0]
report: false
train:
  epochs: 1
  episodes_per_epoch: 2
  cycles: 2
  updates_per_cycle: 2
  eval_episodes: 2
random_exploration:
  probability: 0.5
