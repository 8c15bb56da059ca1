# Results campaign, step 1: the main table. The DT paper's gym config
# (seqrl/configs/dt/base.yaml) on all 20 v5 datasets seqrl makes (hopper, halfcheetah, walker2d, ant x
# random, medium, medium-replay, medium-expert, expert), seed 0, bf16 autocast where the CPU computes it natively (else fp32: train.precision=auto), one torch thread
# per run; evaluated every 5000 steps (20 episodes per target return, each environment's DT-paper
# pair; 100 at the end) in the v5 environment the data comes from: the learning curves of the
# Exploration report's Figures 3-5; the final model by `python -m research.campaign run` also in its v4 version
# (also_evaluate: eval_envs/Hopper-v4.json beside eval/). Seeds 1 and 2 of the medium and expert
# rows: 06_main_table_seeds.yaml.
#
#   python -m research.campaign run --only 01_main_table
name: main_table
description: >-
  DT (paper config) on the 20 v5 datasets, seed 0; evaluated every 5000 steps in v5 (20 episodes
  per target return, 100 at the end), and at the end in v4 (100).
budget: >-
  20 runs; each 20k steps (about 55 minutes at 0.16 s per step, two runs side by side: the
  calibration's rate, bf16 on a CPU with AVX-512 BF16; about 85 minutes in fp32 on an AVX2-only
  one, where train.precision auto picks fp32), 3 evaluations of 20 episodes per target and the final 100 in v5, 100 in v4
  (1-3 minutes per 100; HalfCheetah's episodes always run 1000 steps), its dataset made first when missing
  (4-6 minutes): about 65-75 minutes of a core per run (hopper-medium, evaluated only at the end:
  63 minutes), about 23 hours of one core in all.
base: dt/base                # the shipped config seqrl/configs/dt/base.yaml
overrides:
  train.steps: 20000          # the calibration's (00_calibration.yaml) latest plateau, 10k, twice over
  train.precision: auto       # bf16 where the CPU computes it natively (AMX, AVX-512 BF16), else fp32: config.yaml records which
  train.num_threads: 1
  train.checkpoint_every: 1000  # 4-5 minutes of an fp32 run: a session that ends loses little
evaluation:
  every: 5000                 # the learning curve; the last is the final model's evaluation
  episodes: 100
  interim_episodes: 20         # before the last step (the calibration's 20): the curve; the final keeps 100
also_evaluate:
  - {env_version: 4}          # Hopper-v4 etc., same episodes and seeds; Ant-v4 observed as Ant-v5 (seqrl/envs/versions.py)
settings:                     # target returns: each environment's DT-paper pair (seqrl/envs/scores.py)
  - {name: hopper-random, data.dataset: hopper-random-v5}
  - {name: hopper-medium, data.dataset: hopper-medium-v5}
  - {name: hopper-medium-replay, data.dataset: hopper-medium-replay-v5}
  - {name: hopper-medium-expert, data.dataset: hopper-medium-expert-v5}
  - {name: hopper-expert, data.dataset: hopper-expert-v5}
  - {name: halfcheetah-random, data.dataset: halfcheetah-random-v5}
  - {name: halfcheetah-medium, data.dataset: halfcheetah-medium-v5}
  - {name: halfcheetah-medium-replay, data.dataset: halfcheetah-medium-replay-v5}
  - {name: halfcheetah-medium-expert, data.dataset: halfcheetah-medium-expert-v5}
  - {name: halfcheetah-expert, data.dataset: halfcheetah-expert-v5}
  - {name: walker2d-random, data.dataset: walker2d-random-v5}
  - {name: walker2d-medium, data.dataset: walker2d-medium-v5}
  - {name: walker2d-medium-replay, data.dataset: walker2d-medium-replay-v5}
  - {name: walker2d-medium-expert, data.dataset: walker2d-medium-expert-v5}
  - {name: walker2d-expert, data.dataset: walker2d-expert-v5}
  - {name: ant-random, data.dataset: ant-random-v5}
  - {name: ant-medium, data.dataset: ant-medium-v5}
  - {name: ant-medium-replay, data.dataset: ant-medium-replay-v5}
  - {name: ant-medium-expert, data.dataset: ant-medium-expert-v5}
  - {name: ant-expert, data.dataset: ant-expert-v5}
seeds: [0]
