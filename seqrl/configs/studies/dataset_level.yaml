# "Exploration of Sequence Modeling for Reinforcement Learning" report, section 5.1, Figures 3-5: the baseline DT (3 layers, 1 head, embedding 128,
# K = 20, batch 64, lr 1e-4, 10 epochs; the DT gym code's hyperparameters) trained on the random,
# medium and expert datasets of HalfCheetah, Hopper and Walker2d, each evaluated at the DT paper's
# two target returns. Datasets are the ones seqrl makes (`seqrl data make hopper-medium-v5`; see
# `seqrl data list` for those this installation can make); 3 seeds, 100 episodes per target.
#
#   seqrl sweep studies/dataset_level [--workers N] [--backend ray]
#   seqrl report sweeps/dataset_level
name: dataset_level
description: >-
  DT trained on random, medium and expert data of HalfCheetah, Hopper and Walker2d (Exploration report
  report, section 5.1, Figures 3-5).
budget: >-
  3 environments x 3 levels x 3 seeds = 27 runs; each 100k updates at batch 64 and 10 evaluations
  x 2 targets x 100 episodes (up to 2M environment steps).
base:
  name: dt
  model:
    embed_dim: 128
    n_layer: 3
    n_head: 1
    context_length: 20
    dropout: 0.1
    activation: relu
  train:
    steps: 100000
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
  every: 10000
  episodes: 100
settings:
  - {name: halfcheetah-random, data.dataset: halfcheetah-random-v5, eval.target_returns: [12000, 6000]}
  - {name: halfcheetah-medium, data.dataset: halfcheetah-medium-v5, eval.target_returns: [12000, 6000]}
  - {name: halfcheetah-expert, data.dataset: halfcheetah-expert-v5, eval.target_returns: [12000, 6000]}
  - {name: hopper-random, data.dataset: hopper-random-v5, eval.target_returns: [3600, 1800]}
  - {name: hopper-medium, data.dataset: hopper-medium-v5, eval.target_returns: [3600, 1800]}
  - {name: hopper-expert, data.dataset: hopper-expert-v5, eval.target_returns: [3600, 1800]}
  - {name: walker2d-random, data.dataset: walker2d-random-v5, eval.target_returns: [5000, 2500]}
  - {name: walker2d-medium, data.dataset: walker2d-medium-v5, eval.target_returns: [5000, 2500]}
  - {name: walker2d-expert, data.dataset: walker2d-expert-v5, eval.target_returns: [5000, 2500]}
seeds: 3
resources: {cpus: 1, gpus: 0}
