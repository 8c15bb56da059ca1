# The return-conditioning comparison (issue 52), seqrl's side on hopper-medium-v5: the main table's
# config (01_main_table.yaml: the DT paper's gym settings, K = 20, 20k steps, one thread), five seeds,
# evaluated every 2500 steps with 20 episodes per target on the same episode seeds at every step, in
# fp32 (CORL's DT runs in fp32) and in bf16 (the campaign's precision where the CPU computes it
# natively). CORL's dt.py runs beside it from its own repository (research/conditioning/).
#
#   python -m research.campaign run --only 08_conditioning_hopper
name: conditioning_hopper
description: >-
  DT (paper config) on hopper-medium-v5, five seeds, fp32 and bf16, and in bf16 with CORL's
  activation (GELU), evaluated every 2500 steps (20 episodes per target at each): seqrl's arm of
  the comparison with CORL's DT.
budget: >-
  15 runs; each 20k steps and eight evaluations of 40 episodes: about 35-45 minutes of a core in
  bf16 on a Zen 5 CPU with AVX-512 BF16, longer in fp32.
base: dt/base                # the shipped config seqrl/configs/dt/base.yaml
overrides:
  train.steps: 20000
  train.num_threads: 1
  train.checkpoint_every: 1000
evaluation:
  every: 2500
  episodes: 20
  interim_episodes: 20
settings:
  - {name: hopper-medium-fp32, data.dataset: hopper-medium-v5, train.precision: fp32}
  - {name: hopper-medium-bf16, data.dataset: hopper-medium-v5, train.precision: bf16}
  # one change toward CORL's DT: its activation (seqrl's default is the DT paper's ReLU)
  - {name: hopper-medium-gelu-bf16, data.dataset: hopper-medium-v5, train.precision: bf16, model.activation: gelu}
seeds: [0, 1, 2, 3, 4]
