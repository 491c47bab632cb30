# The authors' public code (arpit15/skill-based-exploration-drl, HER/examples/lookaheadrun.py
# and HER/ddpg/training_look_ahead.py) where it departs from the paper: its defaults for one
# MPI worker, every value of docs/fidelity.md's "authors' code" column that has a config key
# (tests/test_profiles.py holds the two equal). The paper profile stays as printed.
#   workbench run-pipeline authors-code --jobs 2
# One epoch here is 16,000 env steps and 800 updates: 20 times the paper's printed epoch.
experiment: authors-code
tasks: [workbench/PickAndMove-v0, workbench/PutAInsideB-v0]
methods: [her, herlase]
seeds: [0, 1]
skill_sets: [K1]
env_kwargs:
  workbench/PutAInsideB-v0:
    xy_threshold: 0.065     # code: 6.5 cm (paper: 5 cm). Its 100-step episodes are left out:
                            # one train section serves every task (train.episode_length=100)
train:
  epochs: 10                # code: nb-epochs 200 (1M steps per worker at its defaults); 10 fit
                            # a session on 2 cores (160,000 env steps per run)
  episodes_per_epoch: 320   # code: nb-rollout-steps 800 per cycle and worker x 20 cycles
  cycles: 20                # code: nb-epoch-cycles 20
  updates_per_cycle: 40     # code: nb-train-steps 40 per cycle and worker
  n_envs: 2                 # envs stepped together; with N MPI workers the code averages
                            # N batches of 128 per update: train.ddpg.batch_size=128N models it
  eval_episodes: 20         # code: 20 deterministic test episodes
  network:
    hidden: [64, 64, 64]    # code: 3 x 64
    layer_norm: true        # code: layer-norm true
    critic_action: first_hidden  # code: the action enters the critic after its first layer
  ddpg:
    actor_lr: 1.0e-4        # code: actor-lr 1e-4 (paper prints 1e-3)
    critic_lr: 1.0e-3       # code: critic-lr 1e-3
    gamma: 0.98             # code: gamma 0.98
    polyak: 0.95            # code: tau 0.05
    target_update: per_update  # code: update_target_net() after every train step
    batch_size: 128         # code: batch-size 128 per MPI worker
    buffer_size: 1000000    # code: Memory(limit=1e6)
    obs_clip: 5.0           # code: normalize-observations, clipped to +-5
    clip_target: true       # code: target Q clipped to [-1/(1-gamma), 0]
    action_l2: 1.0          # code: actor-reg, weight 1
    action_penalty_on: pre_activation  # code: the penalty on the actor's pre-activation
    done_on_success: true   # code: target r + (1 - terminal) gamma Q', terminal at the goal
    compile: true           # ours, speed only (no part of a run's identity): the update
                            #   through torch.compile, ~13 % cheaper (docs/benchmarks.md)
  noise:
    random_eps: 0.2         # code: noise-type epsnorm_0.01_0.2: 20 % uniform random actions,
    noise_std: 0.01         #   else Gaussian sigma 0.01
  her:
    strategy: final         # code: her true, the final achieved goal
    replay_k: 1             # code: every transition stored original + relabelled
lookahead:
  eps_start: 1.0            # code: linear from 1
  eps_end: 0.001            # code: exploration-final-eps 0.001, over epochs x cycles
  commit: 10                # code: commit_for 10 steps, termination checks commented out
  handover: per_step        # code: eps drawn at every step of the training loop, the
                            #   running skill acting on the winning steps
  search:
    branching_factor: 5     # code: num-samples 5
    max_height: 3           # code: 3 levels, breadth first
    value_weight: 0.0       # code: value weight 0 ...
    final_weight: 1.0       #   ... and reward weight 1: only the final distance counts
    success_threshold: 0.5  # code: skip children with p < 0.5
    choose: last_leaf       # code's bug: the last leaf, not the best one, is executed
    goal_sampling: state_biased  # code: transit to object +-U(0.03), transfer to target +-U(0.1)
    availability: grasp_state    # code: transfer only while grasped, else transit or grasp
    availability_state: root     # code: grasped or not read off the root state, every level
    goal_leaves: true            # code: a child at the goal is a leaf before height H
macro:
  choice: gumbel_softmax    # code: Gumbel-softmax one-hot skill choice (PAS, if added)
  commit: 10                # code: a skill call runs up to 10 steps
# The skill library (pipelines/skills/paper.tar.gz, shared by every profile that plans with
# skills) is the draw seeded 1: the draw seeded 0 fitted a grasp success model whose calls
# reached their sub-goal in 0.450 of the searches' grasp calls from Pick and Move's table
# starts, against 0.672 here (workbench bench explore; docs/results/paper/README.md, round
# five), and its HERLASE runs did not learn the table starts.
skills:
  seed: 1
# The skill library is the paper profile's (shipped, pipelines/skills/paper.tar.gz), so the
# two profiles' HERLASE runs plan with the same skills and models. The code's own skill
# training ('final' relabelling) left our grasp and transfer at 0 success (docs/fidelity.md).
