# The return-conditioning comparison (issue 52), seqrl's side on walker2d-medium-v5: the main table's
# config (01_main_table.yaml: the DT paper's gym settings, K = 20, 20k steps, one thread), three seeds,
# evaluated every 2500 steps with 20 episodes per target on the same episode seeds at every step, in
# fp32 (CORL's DT runs in fp32) and in bf16 (the campaign's precision where the CPU computes it
# natively). CORL's dt.py runs beside it from its own repository (research/conditioning/).
#
#   python -m research.campaign run --only 09_conditioning_walker2d
name: conditioning_walker2d
description: >-
  DT (paper config) on walker2d-medium-v5, three seeds, fp32 and bf16, evaluated every 2500 steps
  (20 episodes per target at each): seqrl's arm of the comparison with CORL's DT.
budget: >-
  6 runs; each 20k steps and eight evaluations of 40 episodes: about 35-45 minutes of a core in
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
  - {name: walker2d-medium-fp32, data.dataset: walker2d-medium-v5, train.precision: fp32}
  - {name: walker2d-medium-bf16, data.dataset: walker2d-medium-v5, train.precision: bf16}
seeds: [0, 1, 2]
