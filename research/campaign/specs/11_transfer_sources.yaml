# Results campaign, the transfer study's sources (the "Exploration of Sequence Modeling for
# Reinforcement Learning" report, section 6.3, the study it could not run): the models that
# 12_transfer.yaml's arms start from. hopper-medium-v5 and walker2d-medium-v5 as the main table
# trains them, and the three medium datasets of Hopper, HalfCheetah and Walker2d at once (one
# transformer body, each task's own state and action layers: seqrl/multi_env.py), 64 windows of
# each task a step, as each single-task run has. The models stay in the run folders outside the
# repository: a committed run whose model/ is gone is trained again (research/campaign/run.py,
# MODEL_SOURCES), so that the arms always have their source.
#
#   python -m research.campaign run --only 11_transfer_sources 12_transfer
name: transfer_sources
description: >-
  DT (paper config) on the transfer study's sources, three seeds: hopper-medium-v5 and
  walker2d-medium-v5 alone (evaluated also in v4, the version-shift arm's "as is"), and the three
  medium datasets of Hopper, HalfCheetah and Walker2d at once (batch 192: 64 windows of each).
budget: >-
  9 runs of 20k steps: the six single-task ones as a main-table run (about 40 minutes of a core in
  bf16 on a Zen 5 CPU with AVX-512 BF16), the three three-task ones about three times that: about
  10 hours of a core.
base: dt/base                # the shipped config seqrl/configs/dt/base.yaml
overrides:
  train.steps: 20000          # as 01_main_table.yaml
  train.precision: auto
  train.num_threads: 1
  train.checkpoint_every: 1000
evaluation:
  every: 5000
  episodes: 20
also_evaluate:
  - {env_version: 4}
settings:
  - {name: hopper-medium, data.dataset: hopper-medium-v5}
  - {name: walker2d-medium, data.dataset: walker2d-medium-v5}
  - name: three-medium
    data.datasets: [hopper-medium-v5, halfcheetah-medium-v5, walker2d-medium-v5]
    train.batch_size: 192
seeds: [0, 1, 2]
