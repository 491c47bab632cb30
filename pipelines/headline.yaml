# The paper's headline (HERLASE learns what HER cannot) from table starts: HER against HERLASE on
# Put A inside B and Pick and Move with the quick profile's settings at the data volume of the
# authors' launcher, 320 episodes = 16,000 env steps per epoch (the paper prints 16), one update
# per env step with the targets moved after every 40 (the paper's ratio, 400 cycles of 40), and
# HERLASE's skill steps cloned into the policy, Q-filtered (`lookahead.imitation`, ours, after
# Nair et al. 2018). 10 epochs = 160,000 env steps per run, 2 seeds: 8 task runs, 42-53 minutes
# each two at a time on 2 cores (measured), so about 4 hours (docs/notebook.md, "The grasp gap";
# results in docs/results/headline/).
#   workbench run-pipeline headline --jobs 2
# HERLASE without the cloning term, the same budget (the control):
#   workbench run-pipeline headline experiment=headline-no-imitation "methods=[herlase]" lookahead.imitation=null
# Put A inside B at 4 seeds (HER's seed-to-seed spread there decides the claim):
#   workbench run-pipeline headline "tasks=[workbench/PutAInsideB-v0]" "seeds=[2,3]" --jobs 2
# HER with exploratory actions that keep the policy's gripper command (ours; the paper's noise
# drops a held object, docs/notebook.md "The noise drops what is held"):
#   workbench run-pipeline headline experiment=headline-grip-policy train.noise.grip=policy "methods=[her]" "tasks=[workbench/PickAndMove-v0]"
experiment: headline
tasks: [workbench/PutAInsideB-v0, workbench/PickAndMove-v0]
methods: [her, herlase]
seeds: [0, 1]
skill_sets: [K1]
skills: {seed: 1}  # the shipped library's draw (pipelines/authors-code.yaml says why)
train:
  epochs: 10
  episodes_per_epoch: 320
  cycles: 400
  updates_per_cycle: 40
  her: {strategy: future, replay_k: 4}
lookahead:
  search: {branching_factor: 5, max_height: 3}
  imitation: {}
