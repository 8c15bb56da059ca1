# Results campaign, a check of one lead: walker2d-medium-expert's DT falls at its first steps
# (docs/results.md, "Why walker2d-medium-expert fails at its start"), where start-drawn windows
# (the DT code's) train an episode's first action once per K draws of any other step's. With
# data.window_sampling=end a drawn step ends its window, and the first action is trained K times
# as often (seqrl/data/sampling.py). Everything else as 01_main_table.yaml, whose seed-0 rows are
# the start-drawn arm the report sets beside these.
#
#   python -m research.campaign run --only 07_window_sampling
name: window_sampling
description: >-
  DT (paper config) with end-drawn training windows (data.window_sampling=end) on walker2d-medium-expert
  and three other datasets, three seeds, evaluated as the main table in v5; beside each, the main table's
  runs of the same seeds (start-drawn windows, the DT code's; seeds 1 and 2 in 06_main_table_seeds.yaml).
budget: >-
  12 runs, each as a main-table run (about 25-30 minutes of a core in bf16 on a Zen 5 CPU with
  AVX-512 BF16, 80-150 in fp32 on an AVX2-only one): 6 hours of a core at most.
base: dt/base                # the shipped config seqrl/configs/dt/base.yaml
overrides:
  data.window_sampling: end
  train.steps: 20000          # as 01_main_table.yaml
  train.precision: auto       # bf16 where the CPU computes it natively (AMX, AVX-512 BF16), else fp32: config.yaml records which
  train.num_threads: 1
  train.checkpoint_every: 1000
evaluation:
  every: 5000                 # as 01_main_table.yaml
  episodes: 100
  interim_episodes: 20
settings:
  - {name: walker2d-medium-expert, data.dataset: walker2d-medium-expert-v5}
  - {name: walker2d-medium, data.dataset: walker2d-medium-v5}
  - {name: hopper-medium-expert, data.dataset: hopper-medium-expert-v5}
  - {name: halfcheetah-medium-expert, data.dataset: halfcheetah-medium-expert-v5}
seeds: [0, 1, 2]
