# The paper's other experiments at the quick budget (15 epochs of 16 episodes = 12,000 env steps
# per run, 2 seeds): Stack A on B and Take A out of B with all five methods (experiment 1's other
# two tasks), the skill sets K1 / K2 / K3 (experiment 2) and the high wall (experiment 3). The
# settings are the quick profile's, so every run the two share (HER and HERLASE-K1 on Pick and
# Move and Put A inside B) is reused from it: 32 task runs beyond the quick profile's, about 2 hours
# on 2 cores.
#   workbench run-pipeline paper-small --jobs 2
# The model-error experiment's refitting variant is the same grid with refit on:
#   workbench run-pipeline paper-small experiment=paper-small-refit "tasks=[workbench/PutAInsideB-v0]" \
#     "methods=[herlase]" "experiments={model_error: {tasks: [workbench/PutAInsideB-v0, workbench/PutAInsideBHighWall-v0], methods: [herlase]}}" \
#     "lookahead.refit={}"
experiment: paper-small
tasks: [workbench/StackAOnB-v0, workbench/TakeAOutOfB-v0]
methods: [her, her_paramnoise, pas, her_pas, herlase]
seeds: [0, 1]
skill_sets: [K1]
skills: {seed: 1}  # the shipped library's draw (pipelines/authors-code.yaml says why)
experiments:
  skill_sets:
    tasks: [workbench/PickAndMove-v0, workbench/PutAInsideB-v0]
    methods: [her, herlase]
    skill_sets: [K1, K2, K3]
  model_error:
    tasks: [workbench/PutAInsideB-v0, workbench/PutAInsideBHighWall-v0]
    methods: [her, herlase]
train:
  epochs: 15
  her: {strategy: future, replay_k: 4}
lookahead:
  search: {branching_factor: 5, max_height: 3}
