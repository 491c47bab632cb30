# DDPG + HER on gymnasium-robotics' Fetch tasks with the paper's learner settings, for
# comparison with published DDPG + HER curves (their epochs hold more interaction than ours:
# 1 epoch here = 16 episodes, as in the paper).
experiment: her-fetch
tasks: [FetchReach-v4, FetchPush-v4, FetchPickAndPlace-v4]
methods: [her]
seeds: [0, 1, 2]
train:
  epochs: 50
  her:
    strategy: future
    replay_k: 4
