# Results campaign, step 2: context length (docs/experiments.md lists the study it repeats). Offline DT with K = 10, 20, 30 on hopper, halfcheetah and walker2d medium (v5), three
# seeds, with the report's training settings (its Table 2: 3 layers, 1 head, embedding 128, ReLU,
# lr 1e-4, batch 8, "5 epochs" read as the DT code's 5 x 10k updates; the rest is the DT gym
# code's, seqrl/configs/dt/base.yaml), bf16 autocast where native (train.precision=auto) and one torch thread per run; evaluated after each
# 10k updates as the DT code does (the report's Figures 7-9 show return mean and std along them):
# 20 episodes per target return before the last, 100 at the end (each environment's DT-paper pair).
#
#   python -m research.campaign run --only 02_context_length
name: context_length
description: >-
  DT with context length K = 10, 20, 30 on hopper, halfcheetah and walker2d medium (v5), 3 seeds,
  the Survey report's batch 8 and 50k updates; evaluated every 10k updates (20 episodes per
  target return, 100 at the end).
budget: >-
  27 runs (3 environments x 3 K x 3 seeds); each 50k updates at batch 8, 4 evaluations of 2 x 20
  episodes and the final 2 x 100. Measured: hopper K = 10 took 51 minutes in all (about 24 updates/s on one core, another
  job on the other); longer contexts take longer. About 25 hours of one core, or 13 with two runs
  at once.
base: dt/base                # the shipped config seqrl/configs/dt/base.yaml
overrides:
  train.steps: 50000
  train.batch_size: 8
  train.precision: auto       # bf16 where the CPU computes it natively (AMX, AVX-512 BF16), else fp32: config.yaml records which
  train.num_threads: 1
  train.checkpoint_every: 5000
evaluation:
  every: 10000                # the DT code's iterations
  episodes: 100
  interim_episodes: 20
settings:
  - {name: hopper, data.dataset: hopper-medium-v5}
  - {name: halfcheetah, data.dataset: halfcheetah-medium-v5}
  - {name: walker2d, data.dataset: walker2d-medium-v5}
grid:
  model.context_length: [10, 20, 30]
seeds: 3
