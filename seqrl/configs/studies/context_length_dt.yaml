# "Survey on Reinforcement Learning via Sequence Modeling using Decision Transformer" report, section 4.3, Figures 7-9 and
# Table 12: offline DT with context length K = 10, 20, 30 on Hopper, Walker2d and HalfCheetah
# medium, evaluated at both of the DT paper's target returns with 100 episodes, 3 runs. As the
# report (its Table 2): 3 layers, 1 head, embedding 128, ReLU, lr 1e-4, batch size 8, "5 epochs"
# (read as the DT code's 5 iterations of 10k updates). Other values are the DT gym code's
# (kzl/decision-transformer gym/experiment.py). The ODT half of the study: context_length_odt.yaml.
#
#   seqrl sweep studies/context_length_dt [--workers N] [--backend ray]
#   seqrl report sweeps/context_length_dt
name: context_length_dt
description: >-
  Offline DT with context length K = 10, 20, 30 on Hopper, Walker2d and HalfCheetah medium, two
  target returns each (docs/experiments.md lists the study it repeats).
budget: >-
  3 environments x 3 context lengths x 3 seeds = 27 runs; each 50k updates at batch 8 and 5
  evaluations x 2 targets x 100 episodes (up to 1M environment steps).
base:
  name: dt
  model:
    embed_dim: 128
    n_layer: 3
    n_head: 1
    dropout: 0.1
    activation: relu
  train:
    steps: 50000
    batch_size: 8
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
  - {name: hopper, data.dataset: hopper-medium-v5, eval.target_returns: [3600, 1800]}
  - {name: walker2d, data.dataset: walker2d-medium-v5, eval.target_returns: [5000, 2500]}
  - {name: halfcheetah, data.dataset: halfcheetah-medium-v5, eval.target_returns: [12000, 6000]}
grid:
  model.context_length: [10, 20, 30]
seeds: 3
resources: {cpus: 1, gpus: 0}
