# The paper's experiments (CoRL 2018, "Model Learning for Look-ahead Exploration in Continuous
# Control") at the budget the paper prints: 16 episodes and 800 updates per epoch, 50 epochs
# (40,000 env steps per run). No method learns a table start at it (docs/reproduction.md); the
# settings where the tasks are learned are the paper profile's. Copy this file and edit it, or
# override keys on the command line, e.g.
#   workbench run-pipeline paper-printed tasks=[workbench/PickAndMove-v0] seeds=[0,1]
experiment: paper-printed
tasks:
  - workbench/PickAndMove-v0
  - workbench/PutAInsideB-v0
  - workbench/StackAOnB-v0
  - workbench/TakeAOutOfB-v0
methods: [her, her_paramnoise, pas, her_pas, herlase]
seeds: [0, 1, 2, 3, 4]
skill_sets: [K1]
# The paper's further experiments, each with its own figure in the report (runs they share
# with the grid above are run once): which skills matter (K1, K2, K3), and how model error
# hurts (one container wall too high to pass over, which no skill data has seen).
experiments:
  skill_sets:
    tasks: [workbench/PickAndMove-v0, workbench/PutAInsideB-v0]
    methods: [her, herlase]  # HER: the paper's "random exploration" line in this figure
    skill_sets: [K1, K2, K3]
  model_error:
    tasks: [workbench/PutAInsideB-v0, workbench/PutAInsideBHighWall-v0]
    methods: [her, herlase]
# The branching-factor timing table (the paper's: 17, 71, 286 s per episode at B = 5, 10, 15).
timing: {branching_factors: [5, 10, 15], episodes: 5}
# Every method learns with the same DDPG + HER; relabelling is the HER paper's 'future'
# (replay_k 4): with the paper's 'final' our skills stay near 0 success for 15-40 epochs
# (docs/fidelity.md). train.her.strategy=final gives the paper's.
train:
  epochs: 50
  her: {strategy: future, replay_k: 4}
lookahead:
  eps_start: 1.0
  eps_end: 0.001
  search: {branching_factor: 5, max_height: 3}
# The skill library every skill-based method shares (defaults: transit 60, grasp 40, transfer
# 30 epochs with 'future' relabelling; 20,000 outcome records per skill; T 3 x 1000, u (50, 100)).
skills:
  seed: 1  # the shipped library's draw (pipelines/authors-code.yaml says why)
