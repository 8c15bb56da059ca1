# A small version of context_length_dt.yaml that runs on a laptop in minutes: K = 10 and 20 on
# Hopper medium, 2 seeds, a small model and 2000 updates. Its report is the one shown in
# docs/experiments.md. Make the dataset first (50k transitions are enough for the demo):
#
#   seqrl data make hopper-medium-v5 --transitions 50000
#   seqrl sweep studies/demo_context_length --workers 2
#   seqrl sweep studies/demo_context_length --backend ray     # the same, on Ray
#   seqrl report sweeps/demo_context_length
name: demo_context_length
description: >-
  Context length K = 10 and 20 for a small DT on Hopper medium (50k transitions made by seqrl), 2
  seeds, 2000 updates: a short-budget version of context_length_dt.yaml.
budget: >-
  2 settings x 2 seeds = 4 runs; each 2000 updates at batch 32 and 4 evaluations x 2 targets x
  10 episodes.
base:
  name: dt
  data:
    dataset: hopper-medium-v5
  model:
    embed_dim: 64
    n_layer: 2
    n_head: 1
    dropout: 0.1
  train:
    steps: 2000
    batch_size: 32
    warmup_steps: 200
    log_every: 50
    checkpoint_every: 500
evaluation:
  every: 500
  target_returns: [3600, 1800]
  episodes: 10
grid:
  model.context_length: [10, 20]
seeds: 2
