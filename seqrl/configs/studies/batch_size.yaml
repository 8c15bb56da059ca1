# "Exploration of Sequence Modeling for Reinforcement Learning" report, sections 5.2 (architecture) and
# 5.3 (tokenization): the baseline DT (3 layers, 1 head, embedding 128, K = 20, batch 64, lr 1e-4,
# 10 epochs; the DT gym code's hyperparameters, kzl/decision-transformer gym/experiment.py) trained on
# HalfCheetah medium, one value changed at a time. The report states no seed or episode count:
# 3 seeds and the DT code's 100 evaluation episodes per target.
#
#   seqrl sweep studies/batch_size [--workers N] [--backend ray]
#   seqrl report sweeps/batch_size
name: batch_size
description: >-
  DT on HalfCheetah medium with batch size 16, 32, 64 (default), 128, 256 (docs/experiments.md lists the study it repeats). Every setting takes the same number of updates, so larger batches see more data.
budget: >-
  5 settings x 3 seeds = 15 runs; each 100k updates and 10 evaluations x 2 targets x 100 episodes
  (up to 2M environment steps); batch 256 costs about 4x the compute of batch 64 per update.
base:
  name: dt
  data:
    dataset: halfcheetah-medium-v5
  model:
    embed_dim: 128
    n_layer: 3
    n_head: 1
    context_length: 20
    dropout: 0.1
    activation: relu
  train:
    steps: 100000           # "10 epochs": the DT code's 10 iterations of 10k updates
    batch_size: 64
    learning_rate: 1.0e-4
    weight_decay: 1.0e-4
    warmup_steps: 10000
    grad_clip: 0.25
    log_every: 100
    checkpoint_every: 10000
  eval:
    max_episode_steps: 1000
evaluation:
  every: 10000              # after each of the 10 iterations, as the DT code
  target_returns: [12000, 6000]
  episodes: 100             # the DT code's num_eval_episodes
seeds: 3
resources: {cpus: 1, gpus: 0}   # per run; on a GPU cluster e.g. {cpus: 2, gpus: 0.25} packs 4 runs per GPU
grid:
  train.batch_size: [16, 32, 64, 128, 256]
