# Decision Transformer on Atari: the DT paper's setup, from kzl/decision-transformer
# (atari/run_dt_atari.py, atari/mingpt/model_atari.py, atari/mingpt/trainer_atari.py).
# The per-game files (breakout.yaml, pong.yaml, qbert.yaml, seaquest.yaml) build on this one and
# set the dataset, the target return, the timestep range and, for Pong, K and the batch size.
#
# Data: a dataset seqrl made (`seqrl data make breakout-dqn-replay-v5 --transitions 50000`), or a
# DQN Replay folder: data.dataset=/path/to/dqn-replay/Breakout/1/replay_logs (500k steps sampled as
# the DT code samples them). Frames are stored once; 4-frame stacks are rebuilt per batch.
name: dt-atari
data:
  dataset: breakout-dqn-replay-v5
  return_scale: null  # the game's (seqrl.envs.atari.GAMES): raw returns / scale
  timestep_limit: 2655
model:
  embed_dim: 128
  n_layer: 6
  n_head: 8
  context_length: 30  # K
  dropout: 0.1  # minGPT's embd/resid/attn dropout
  activation: gelu  # minGPT's MLP (atari/mingpt/model_atari.py; the DT gym code's is ReLU)
  action_head: categorical  # logits over the minimal action set, cross-entropy loss
  position_embedding: learned  # minGPT's per-token pos_emb, on top of the timestep embedding
train:
  # 5 epochs over 500k steps at batch 128: 500000 * 5 / 128
  steps: 19532
  batch_size: 128
  learning_rate: 6.0e-4
  betas: [0.9, 0.95]
  weight_decay: 0.1
  grad_clip: 1.0
  # warm-up over 512 * 20 tokens; a batch holds 128 * 30 action targets: 2.7 updates. The DT code's
  # cosine reaches 10% at 2 * 500000 * K tokens (7813 updates here) and then rises again; seqrl's
  # cosine ends at 10% at train.steps and stays there
  warmup_steps: 3
  lr_schedule: cosine
  log_every: 100
  checkpoint_every: 2000
eval:
  episodes: 10  # the DT code plays 10 episodes per evaluation
  deterministic: false  # the DT code samples actions from the softmax (temperature 1)
  max_episode_steps: 27000  # ALE's 108k-frame cap at frame skip 4
