# HER against HERLASE on Pick and Move and Put A inside B, 2 seeds, 15 epochs: large enough
# that the difference shows (on Pick and Move), small enough for a laptop. The skill library is
# the paper profile's (same settings, so the two share its cached stages); building it the
# first time takes about 45 minutes on 2 cores, the task runs under 20 more.
#   workbench run-pipeline quick --jobs 2
experiment: quick
tasks: [workbench/PickAndMove-v0, workbench/PutAInsideB-v0]
methods: [her, herlase]
seeds: [0, 1]
skill_sets: [K1]
skills: {seed: 1}  # the shipped library's draw (pipelines/authors-code.yaml says why)
train:
  epochs: 15
  her: {strategy: future, replay_k: 4}
lookahead:
  search: {branching_factor: 5, max_height: 3}
