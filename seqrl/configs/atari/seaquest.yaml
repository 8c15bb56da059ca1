# DT on Seaquest (DT paper: 2.5 +- 0.4 gamer-normalized).
base: base.yaml
name: dt-seaquest
data:
  dataset: seaquest-dqn-replay-v5
  timestep_limit: 5000  # not given in the sources at hand: a round number above the others
eval:
  target_returns: [1150]
