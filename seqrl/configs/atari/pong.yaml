# DT on Pong (DT paper: 106.1 +- 8.1 gamer-normalized). The DT code uses K = 50 and batch 512 here.
base: base.yaml
name: dt-pong
data:
  dataset: pong-dqn-replay-v5
  timestep_limit: 4702  # largest timestep 4701: the DT code sizes its table by the sample's (atari/run_dt_atari.py)
model:
  context_length: 50
train:
  steps: 4883  # 5 epochs over 500k steps at batch 512
  batch_size: 512
  warmup_steps: 1  # 512 * 20 tokens at 512 * 50 tokens a batch
eval:
  target_returns: [20]
