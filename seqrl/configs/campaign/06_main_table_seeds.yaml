# Results campaign, step 5: seeds 1 and 2 of the main table's medium and expert rows,
# with everything else as 01_main_table.yaml (same setting names, so the main table joins them).
#
#   seqrl campaign run --only 06_main_table_seeds
name: main_table_seeds
description: >-
  Seeds 1 and 2 of the main table's medium and expert rows (DT paper config, evaluated as the
  main table: every 5000 steps in v5, 100 episodes per target at the end in v5 and in v4).
budget: >-
  16 runs (4 environments x medium, expert x 2 seeds); each as a main-table run (about 60-70
  minutes): about 9 hours with two runs at once.
base: ../dt/base.yaml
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
  - {name: hopper-expert, data.dataset: hopper-expert-v5}
  - {name: halfcheetah-medium, data.dataset: halfcheetah-medium-v5}
  - {name: halfcheetah-expert, data.dataset: halfcheetah-expert-v5}
  - {name: walker2d-medium, data.dataset: walker2d-medium-v5}
  - {name: walker2d-expert, data.dataset: walker2d-expert-v5}
  - {name: ant-medium, data.dataset: ant-medium-v5}
  - {name: ant-expert, data.dataset: ant-expert-v5}
seeds: [1, 2]
