# The paper's experiments (CoRL 2018, "Model Learning for Look-ahead Exploration in Continuous
# Control") at the settings where its tasks are learned: the learner as the authors' code ran it
# (pipelines/authors-code.yaml, which this profile extends) at the code's data volume, 16,000 env
# steps per epoch, with one update per env step (the paper's 40 updates per cycle of 2 episodes,
# here 400 cycles of 40), the paper's per-step hand-over to skills (Algorithm 1), and the paper's
# tasks (Put A inside B's 5 cm, not the code's 6.5), and the code's done on success in the TD
# target (train.ddpg.done_on_success, from authors-code). At the printed budget (16 episodes per
# epoch) no method learns a table start: that profile is paper-printed. docs/fidelity.md says
# why this is the default.
#   workbench run-pipeline paper --jobs 2
# One run is 160,000 env steps, 10-50 minutes of a core on the 2-core VMs so far (docs/benchmarks.md, "Where a
# run's time goes"); a cell at a time, e.g.:
#   workbench run-pipeline paper "tasks=[workbench/PickAndMove-v0]" "methods=[her, herlase]" "seeds=[0]"
extends: authors-code
experiment: paper
tasks:
  - workbench/PickAndMove-v0
  - workbench/PutAInsideB-v0
  - workbench/StackAOnB-v0
  - workbench/TakeAOutOfB-v0
methods: [her, her-grip-policy, her_paramnoise, pas, her_pas, herlase, herlase-grip-policy]
seeds: [0, 1, 2, 3, 4]
skill_sets: [K1]
# HER whose exploratory actions keep the policy's gripper command (ours): the paper's noise drops
# a held object (docs/notebook.md, "The noise drops what is held"), so "HERLASE learns what HER
# cannot" is judged against this stronger HER too, a line of its own. HERLASE's steps between
# skill calls explore through the same noise, so HERLASE with the policy's grip is a line too:
# the two methods compared under the noise that keeps a held object (Pick and Move seed 0 from
# the table: 0.400 with the paper's noise, 0.855 with it; docs/results/paper/README.md, round
# eleven).
variants:
  her-grip-policy:
    method: her
    set: [train.noise.grip=policy]
  herlase-grip-policy:
    method: herlase
    set: [train.noise.grip=policy]
# The paper's further experiments, each with its own figure in the report (runs they share
# with the grid above are run once): which skills matter (K1, K2, K3), and how model error
# hurts (one container wall too high to pass over, which no skill data has seen).
experiments:
  skill_sets:
    tasks: [workbench/PickAndMove-v0, workbench/PutAInsideB-v0]
    methods: [her, herlase]  # HER: the paper's "random exploration" line in this figure
    skill_sets: [K1, K2, K3]
    seeds: [0, 1, 2]
  model_error:
    tasks: [workbench/PutAInsideB-v0, workbench/PutAInsideBHighWall-v0]
    methods: [her, herlase]
    seeds: [0, 1, 2]
# The branching-factor timing table (the paper's: 17, 71, 286 s per episode at B = 5, 10, 15).
timing: {branching_factors: [5, 10, 15], episodes: 5}
env_kwargs:
  workbench/PutAInsideB-v0:
    xy_threshold: 0.05      # the paper's 5 cm (the code's 6.5 cm is authors-code's)
  workbench/StackAOnB-v0:
    # the touch with B asked of goals on B's top alone: every goal the env draws, tested as
    # the paper tests it; a hindsight goal off B rewards the distance. Asked of every goal,
    # hindsight rewards only where the object already lay on B and no seed learned
    # (docs/results/paper/README.md, round seven; docs/fidelity.md)
    hindsight_contact: false
train:
  epochs: 10                # 160,000 env steps per run
  cycles: 400               # x 40 updates: one update per env step
lookahead:
  # the paper's "maximum skill episode length" counted in env steps since the call began,
  # whoever acted (authors-code keeps the code's count of the skill's own steps). Chosen at
  # this budget on Pick and Move (docs/results/paper/README.md, round four) with two skill
  # libraries that are no longer shipped: on the earlier one 0.275 / 0.065 from the table
  # against 0.040 / 0.020 (seeds 0 / 1); on the seed-0 draw no difference (0.025 / 0.010
  # against 0.005 / 0.045). On the shipped draw (skills.seed=1), plan P2 in
  # docs/reproduction.md, 3 seeds each: no difference, 0.568 from the table with either
  # (since_start 0.400 / 0.695 / 0.610, skill_acted 0.650 / 0.545 / 0.510; two-sided p = 1.0;
  # docs/results/paper/diagnosis/p2/). Kept, since the 102 bundles' identities hold it
  call_steps: since_start
