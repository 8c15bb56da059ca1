# Results campaign, step 4b: architecture (docs/experiments.md lists the study it repeats).
# The DT paper's gym config (seqrl/configs/dt/base.yaml: embedding 128, 3 layers, 1 head, batch 64) on
# halfcheetah-medium-v5, one value changed at a time: hidden size 32-512, layers 1-6, heads 1-8,
# batch size 16-256. One seed, bf16 autocast where native (train.precision=auto), one torch thread per run, 100 episodes per target
# return at the end, 20 every 5000 steps before it (the report's Figures 6-9 are learning curves).
#
#   python -m research.campaign run --only 05_architecture
name: architecture
description: >-
  DT on halfcheetah-medium-v5 with one architecture or batch-size value changed at a time from the
  paper config, one seed.
budget: >-
  16 runs; the baseline costs about 55 minutes for 20k steps plus 5-10 minutes of evaluation, but
  the wide and large-batch runs cost more (roughly: embedding 256 2-3x, 512 6-10x, 6 layers 2x,
  batch 128 2x, batch 256 4x): about 18 hours with two runs at once, most of it in the
  embedding-512 and batch-256 runs.
base: dt/base                # the shipped config seqrl/configs/dt/base.yaml
overrides:
  data.dataset: halfcheetah-medium-v5
  train.steps: 20000          # as 01_main_table.yaml (the calibration's latest plateau, twice over)
  train.precision: auto       # bf16 where the CPU computes it natively (AMX, AVX-512 BF16), else fp32: config.yaml records which
  train.num_threads: 1
  train.checkpoint_every: 1000  # 4-5 minutes of an fp32 run: a session that ends loses little
evaluation:
  every: 5000                 # learning curves, as 01_main_table.yaml
  episodes: 100
  interim_episodes: 20         # before the last step (the calibration's 20): the curve; the final keeps 100
settings:
  - {name: baseline}
  - {name: embed_dim=32, model.embed_dim: 32}
  - {name: embed_dim=64, model.embed_dim: 64}
  - {name: embed_dim=256, model.embed_dim: 256}
  - {name: embed_dim=512, model.embed_dim: 512}
  - {name: n_layer=1, model.n_layer: 1}
  - {name: n_layer=2, model.n_layer: 2}
  - {name: n_layer=4, model.n_layer: 4}
  - {name: n_layer=6, model.n_layer: 6}
  - {name: n_head=2, model.n_head: 2}
  - {name: n_head=4, model.n_head: 4}
  - {name: n_head=8, model.n_head: 8}
  - {name: batch_size=16, train.batch_size: 16}
  - {name: batch_size=32, train.batch_size: 32}
  - {name: batch_size=128, train.batch_size: 128}
  - {name: batch_size=256, train.batch_size: 256}
seeds: [0]
