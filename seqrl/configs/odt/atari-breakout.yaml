# ODT on Atari Breakout, the Survey report's setting (section 3.3, Tables 8 and 9): 6 layers,
# 8 heads, embedding 128, K = 20, ReLU, lr 1e-4, batch 8, 300 updates between rollouts;
# evaluation RTG 90 and exploration RTG 180; pretraining on the trajectories with the top
# 0.2 % of returns. Values the report does not give are those of dt-architecture.yaml (the ODT code's:
# warm-up, weight decay, clip, temperature; 25000 pretraining updates, 100 rounds, buffer 1000).
#
# Discrete actions: the categorical head (a softmax policy, so exploration samples from it) with
# CategoricalODTObjective. The report's target entropy -dim(A) cannot bind for a categorical
# (its entropy is >= 0), so online.target_entropy: null means 0.5 * log|A| (0.69 nats for
# Breakout's 4 actions; the choice is explained in seqrl/training/odt_objective.py).
#
# Data: a dataset seqrl made (`seqrl data make breakout-dqn-replay-v5 --transitions 50000`) or a
# DQN Replay folder (data.dataset=/path/to/Breakout/1/replay_logs). The replay buffer keeps single
# frames (7 kB a step): 1000 trajectories of 1000 steps hold about 7 GB, so lower
# online.buffer_size on a small machine.
name: odt-atari-breakout
data:
  dataset: breakout-dqn-replay-v5
  return_scale: null  # the game's (seqrl.envs.atari.GAMES): 30 for Breakout
  timestep_limit: 2655  # the DT code's timestep table for Breakout (as atari/breakout.yaml)
  top_fraction: 0.002  # pretraining data: the top 0.2 % of trajectories by return (report 3.3)
model:
  action_head: categorical
  embed_dim: 128
  n_layer: 6
  n_head: 8
  context_length: 20
  dropout: 0.1
  activation: relu
train:
  batch_size: 8
  learning_rate: 1.0e-4
  weight_decay: 5.0e-4
  warmup_steps: 10000
  grad_clip: 0.25
  log_every: 100
  checkpoint_every: 5000
eval:
  target_returns: [90]
  episodes: 20
  # sampled from the softmax, as the DT Atari code evaluates (an argmax policy can stall in
  # Breakout, never pressing FIRE after losing a life, until the step limit)
  deterministic: false
  max_episode_steps: 27000  # ALE's 108k-frame cap at frame skip 4
online:
  pretrain_updates: 25000
  rounds: 100
  updates_per_round: 300
  episodes_per_round: 1
  eval_every: 10
  buffer_size: 1000
  exploration_return: 180
  init_temperature: 0.1
  target_entropy: null
  temperature_lr: 1.0e-4
