# Results campaign, step 5: seeds 1 and 2 of every non-random row of the main table,
# with everything else as 01_main_table.yaml (same setting names, so the main table joins them).
#
#   python -m research.campaign run --only 06_main_table_seeds
name: main_table_seeds
description: >-
  Seeds 1 and 2 of the main table's non-random rows (DT paper config, evaluated as the
  main table: every 5000 steps in v5, 100 episodes per target at the end in v5 and in v4).
budget: >-
  32 runs (4 environments x medium, medium-replay, medium-expert, expert x 2 seeds); each as a
  main-table run (about 25-30 minutes of a core in bf16 on a Zen 5 CPU, 60-90 in fp32 on an AVX2
  one): 15-45 hours of a core.
base: dt/base                # the shipped config seqrl/configs/dt/base.yaml
overrides:
  train.steps: 20000          # as 01_main_table.yaml
  train.precision: auto       # bf16 where the CPU computes it natively (AMX, AVX-512 BF16), else fp32: config.yaml records which
  train.num_threads: 1
  train.checkpoint_every: 1000  # 4-5 minutes of an fp32 run: a session that ends loses little
evaluation:
  every: 5000                 # as 01_main_table.yaml
  episodes: 100
  interim_episodes: 20         # before the last step (the calibration's 20): the curve; the final keeps 100
also_evaluate:
  - {env_version: 4}
settings:
  - {name: hopper-medium, data.dataset: hopper-medium-v5}
  - {name: hopper-medium-replay, data.dataset: hopper-medium-replay-v5}
  - {name: hopper-medium-expert, data.dataset: hopper-medium-expert-v5}
  - {name: hopper-expert, data.dataset: hopper-expert-v5}
  - {name: halfcheetah-medium, data.dataset: halfcheetah-medium-v5}
  - {name: halfcheetah-medium-replay, data.dataset: halfcheetah-medium-replay-v5}
  - {name: halfcheetah-medium-expert, data.dataset: halfcheetah-medium-expert-v5}
  - {name: halfcheetah-expert, data.dataset: halfcheetah-expert-v5}
  - {name: walker2d-medium, data.dataset: walker2d-medium-v5}
  - {name: walker2d-medium-replay, data.dataset: walker2d-medium-replay-v5}
  - {name: walker2d-medium-expert, data.dataset: walker2d-medium-expert-v5}
  - {name: walker2d-expert, data.dataset: walker2d-expert-v5}
  - {name: ant-medium, data.dataset: ant-medium-v5}
  - {name: ant-medium-replay, data.dataset: ant-medium-replay-v5}
  - {name: ant-medium-expert, data.dataset: ant-medium-expert-v5}
  - {name: ant-expert, data.dataset: ant-expert-v5}
seeds: [1, 2]
