# DT on Qbert (DT paper: 15.4 +- 11.4 gamer-normalized).
base: base.yaml
name: dt-qbert
data:
  dataset: qbert-dqn-replay-v5
  timestep_limit: 3902  # largest timestep 3901: the DT code sizes its table by the sample's (atari/run_dt_atari.py)
eval:
  target_returns: [14000]
