# Remedies for the DT's swings between checkpoints, each one flag away from the main table's config
# (01_main_table.yaml, the DT paper's gym settings), on hopper-medium-v5 and walker2d-medium-v5,
# three seeds, in bf16, evaluated as the return-conditioning comparison (08/09: every 2500 steps,
# 20 episodes per target), whose bf16 arm is the baseline: an exponential moving average of the
# weights for evaluation and the saved model, the DT Atari code's cosine decay after warm-up, and
# end-drawn training windows (an episode's first action trained K times as often).
#
#   python -m research.campaign run --only 10_stability
name: stability
description: >-
  DT (paper config) with one remedy each (weight average, cosine learning-rate decay, end-drawn
  windows) on hopper-medium-v5 and walker2d-medium-v5, three seeds, bf16, evaluated every 2500 steps
  (20 episodes per target): against the comparison's bf16 arm, the spread across evaluations.
budget: >-
  18 runs; each as a comparison run (about 45-50 minutes of a core in bf16 on a Zen 5 CPU with
  AVX-512 BF16): about 15 hours of a core.
base: dt/base                # the shipped config seqrl/configs/dt/base.yaml
overrides:
  train.steps: 20000
  train.num_threads: 1
  train.checkpoint_every: 1000
  train.precision: bf16
evaluation:
  every: 2500
  episodes: 20
  interim_episodes: 20
settings:
  - {name: hopper-medium-ema, data.dataset: hopper-medium-v5, train.ema_decay: 0.999}
  - {name: hopper-medium-cosine, data.dataset: hopper-medium-v5, train.lr_schedule: cosine}
  - {name: hopper-medium-end-windows, data.dataset: hopper-medium-v5, data.window_sampling: end}
  - {name: walker2d-medium-ema, data.dataset: walker2d-medium-v5, train.ema_decay: 0.999}
  - {name: walker2d-medium-cosine, data.dataset: walker2d-medium-v5, train.lr_schedule: cosine}
  - {name: walker2d-medium-end-windows, data.dataset: walker2d-medium-v5, data.window_sampling: end}
seeds: [0, 1, 2]
