# "Survey on Reinforcement Learning via Sequence Modeling using Decision Transformer" report, sections 3.2.2, 4.2 and 4.3, Figures 10-12 and Table 13: the Online Decision
# Transformer with context length K = 10, 20, 30 on Hopper, Walker2d and HalfCheetah medium.
# Everything else is the report's ODT setting, odt/dt-architecture (the DT architecture for
# both phases, batch 8, 25k pretraining updates, then 100 rounds of 1 rollout + 300 updates, replay
# buffer 1000); exploration returns-to-go as the report's Table 5 (7200 / 10000 / 12000, the
# per-task files beside dt-architecture.yaml). Evaluated at both of the DT paper's target returns, as
# context_length_dt.yaml, so the two halves compare offline DT with ODT at the same targets; the
# report itself evaluates finetuned ODT at 3600 / 5000 / 6000. Runs with kind `odt` call
# seqrl.online.finetune (evaluation files eval/round_*.json, read by `seqrl report`).
#
#   seqrl sweep studies/context_length_odt [--workers N] [--backend ray]
#   seqrl report sweeps/context_length_odt
name: context_length_odt
kind: odt
description: >-
  Online Decision Transformer (offline pretraining, then online finetuning) with context length K
  = 10, 20, 30 on Hopper, Walker2d and HalfCheetah medium, two target returns each (Survey report
  report, Figures 10-12, Table 13).
budget: >-
  3 environments x 3 context lengths x 3 seeds = 27 runs; each 25k pretraining updates, 100 online
  rounds of 1 rollout and 300 updates (55k updates at batch 8, up to 100k online environment
  steps) and 11 evaluations x 2 targets x 100 episodes (up to 2.2M environment steps).
base: ../odt/dt-architecture.yaml
settings:
  - name: hopper
    data.dataset: hopper-medium-v5
    eval.target_returns: [3600, 1800]
    online.exploration_return: 7200
  - name: walker2d
    data.dataset: walker2d-medium-v5
    eval.target_returns: [5000, 2500]
    online.exploration_return: 10000
  - name: halfcheetah
    data.dataset: halfcheetah-medium-v5
    eval.target_returns: [12000, 6000]
    online.exploration_return: 12000
grid:
  model.context_length: [10, 20, 30]
seeds: 3
resources: {cpus: 1, gpus: 0}
