# The authors' code's values (arpit15/skill-based-exploration-drl, one MPI worker), key by
# key: what tests/test_profiles.py checks pipelines/authors-code.yaml and the table of
# docs/fidelity.md ("The authors' code as a profile") against. `code` says where the value
# comes from in the code, as read.

train.episodes_per_epoch:
  value: 320
  code: '`nb-rollout-steps` 800 per cycle x 20 cycles / 50 steps'
train.cycles:
  value: 20
  code: '`nb-epoch-cycles` 20'
train.updates_per_cycle:
  value: 40
  code: '`nb-train-steps` 40'
train.ddpg.batch_size:
  value: 128
  code: '128 per MPI worker, gradients averaged over the workers (one worker here; N workers: `train.ddpg.batch_size=128N`)'
train.ddpg.buffer_size:
  value: 1000000
  code: '`Memory(limit=1e6)`'
train.eval_episodes:
  value: 20
  code: 20 deterministic episodes
train.network.hidden:
  value: [64, 64, 64]
  code: 3 x 64
train.network.layer_norm:
  value: true
  code: '`layer-norm` true'
train.network.critic_action:
  value: first_hidden
  code: after the first layer
train.ddpg.actor_lr:
  value: 1.0e-4
  code: '`actor-lr` 1e-4'
train.ddpg.critic_lr:
  value: 1.0e-3
  code: '`critic-lr` 1e-3'
train.ddpg.gamma:
  value: 0.98
  code: '0.98'
train.ddpg.polyak:
  value: 0.95
  code: tau 0.05
train.ddpg.target_update:
  value: per_update
  code: '`update_target_net()` after every train step'
train.ddpg.obs_clip:
  value: 5.0
  code: '`normalize-observations`, +-5'
train.ddpg.clip_target:
  value: true
  code: '[-1/(1-gamma), 0]'
train.ddpg.action_l2:
  value: 1.0
  code: '`actor-reg`, weight 1'
train.ddpg.action_penalty_on:
  value: pre_activation
  code: the actor's pre-activation
train.ddpg.done_on_success:
  value: true
  code: 'target `r + (1 - terminal) * gamma * Q''`, terminal at the goal (`HER/ddpg/ddpg.py`)'
train.noise.random_eps:
  value: 0.2
  code: '`epsnorm_0.01_0.2`: 20 % uniform'
train.noise.noise_std:
  value: 0.01
  code: '`epsnorm_0.01_0.2`: sigma 0.01'
train.her.strategy:
  value: final
  code: '`her`, the final goal'
train.her.replay_k:
  value: 1
  code: every transition stored original + relabelled
lookahead.eps_start:
  value: 1.0
  code: '1'
lookahead.eps_end:
  value: 0.001
  code: '`exploration-final-eps` 0.001'
lookahead.commit:
  value: 10
  code: '`commit_for` 10 steps, termination checks commented out'
lookahead.handover:
  value: per_step
  code: eps drawn at every step of the training loop, the running skill acting on the winning steps
lookahead.search.branching_factor:
  value: 5
  code: '`num-samples` 5'
lookahead.search.max_height:
  value: 3
  code: '3'
lookahead.search.success_threshold:
  value: 0.5
  code: p < 0.5 skipped
lookahead.search.value_weight:
  value: 0.0
  code: '0'
lookahead.search.final_weight:
  value: 1.0
  code: '1'
lookahead.search.choose:
  value: last_leaf
  code: the last leaf (a bug)
lookahead.search.goal_sampling:
  value: state_biased
  code: 'transit: object +-U(0.03); transfer: target +-U(0.1)'
lookahead.search.availability:
  value: grasp_state
  code: transfer only when grasped, else transit or grasp
macro.choice:
  value: gumbel_softmax
  code: Gumbel-softmax one-hot
macro.commit:
  value: 10
  code: up to 10 steps
env_kwargs.workbench/PutAInsideB-v0.xy_threshold:
  value: 0.065
  code: 6.5 cm
lookahead.search.availability_state:
  value: root
  code: 'the root state, every level (`MC_planning_with_memories_traj.py`: `env.obj_grasped(state)`)'
lookahead.search.goal_leaves:
  value: true
  code: 'a child at the goal is a leaf before height H (`MC_planning_with_memories_traj.py`: `calc_reward(next_state) == 0`)'
