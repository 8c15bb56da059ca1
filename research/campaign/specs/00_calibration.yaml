# Results campaign, step 0: budget calibration. The DT paper's gym config
# (seqrl/configs/dt/base.yaml) on hopper-medium-v5 and halfcheetah-medium-v5 to 50k steps, evaluated
# every 5k steps with 20 episodes per target return, with the fastest validated settings (bf16
# autocast, one torch thread per run). The campaign's step budget (train.steps of
# 01_main_table.yaml, 04_tokenization.yaml, 05_architecture.yaml, 06_main_table_seeds.yaml)
# follows the step where these curves are within noise of their later level (`plateau_step` in
# seqrl/experiments/campaign_report.py; docs/results.md plots the curves and lists the steps):
# hopper-medium's at 10k and halfcheetah-medium's at 5k, so 20k, twice over, since the other
# datasets were not calibrated.
#
#   python -m research.campaign run --only 00_calibration        (or: seqrl sweep campaign/00_calibration)
name: calibration
description: >-
  Budget calibration: the DT paper's config on hopper-medium-v5 and halfcheetah-medium-v5 to 50k
  steps, evaluated every 5k steps with 20 episodes per target return.
budget: >-
  2 runs; each 50k steps (about 70 minutes at 0.083 s per step in bf16 on one thread, measured) and
  10 evaluations x 2 targets x 20 episodes: about 80 minutes per run, both at once.
base: dt/base                # the shipped config seqrl/configs/dt/base.yaml
overrides:
  train.steps: 50000
  train.precision: bf16
  train.num_threads: 1
  train.checkpoint_every: 5000
evaluation:
  every: 5000
  episodes: 20
settings:                     # target returns: each environment's DT-paper pair (seqrl/envs/scores.py)
  - {name: hopper-medium, data.dataset: hopper-medium-v5}
  - {name: halfcheetah-medium, data.dataset: halfcheetah-medium-v5}
seeds: [0]
