# Results campaign, step 4a: tokenization (docs/experiments.md lists the study it repeats).
# The DT paper's gym config (seqrl/configs/dt/base.yaml) on halfcheetah-medium-v5 with the six stacking
# orders of return-to-go (R), state (S) and action (A) tokens (RSA is the original; orders starting
# with A get a learned begin token), and information integration off/on (both arms train the state
# and return heads with loss weight 1, without which the variant changes nothing). Two seeds, bf16
# autocast where native (train.precision=auto), one torch thread per run, evaluated every 5000 steps (20 episodes per target return,
# 100 at the end: the report's Figures 10-11 are learning curves). (Step 3 of the
# campaign, offline vs online with ODT, comes later.)
#
#   python -m research.campaign run --only 04_tokenization
name: tokenization
description: >-
  DT on halfcheetah-medium-v5: the six token orders and information integration off/on, 2 seeds.
budget: >-
  16 runs (8 settings x 2 seeds); each 20k steps (about 55 minutes in bf16, 80 in fp32 on an
  AVX2-only CPU; the integration arms a little more), 3 evaluations of 2 x 20 HalfCheetah episodes of 1000 steps and the final 2 x 100 (2-3
  minutes): about 16 hours of one core.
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
  - {name: token_order=RSA, model.token_order: RSA}
  - {name: token_order=RAS, model.token_order: RAS}
  - {name: token_order=SRA, model.token_order: SRA}
  - {name: token_order=SAR, model.token_order: SAR}
  - {name: token_order=ARS, model.token_order: ARS}
  - {name: token_order=ASR, model.token_order: ASR}
  - {name: integration=off, model.information_integration: false, model.predict_state: true, model.predict_return: true,
     train.state_loss_weight: 1.0, train.return_loss_weight: 1.0}
  - {name: integration=on, model.information_integration: true, model.predict_state: true, model.predict_return: true,
     train.state_loss_weight: 1.0, train.return_loss_weight: 1.0}
seeds: 2
