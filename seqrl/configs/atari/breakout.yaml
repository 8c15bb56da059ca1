# DT on Breakout (DT paper: 267.5 +- 97.5 gamer-normalized on 1% of DQN Replay).
base: base.yaml
name: dt-breakout
data:
  dataset: breakout-dqn-replay-v5
  # the DT code's timestep table covers the largest timestep of its 500k-step sample:
  # 2654 for Breakout (the DT code sizes its table by the sample's, atari/run_dt_atari.py); timesteps are clipped to timestep_limit - 1
  timestep_limit: 2655
eval:
  target_returns: [90]
