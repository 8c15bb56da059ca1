# Results campaign, the transfer study: a DT finetuned from one of 11_transfer_sources.yaml's
# models against the same training from scratch, at the same steps, on the same target data, three
# seeds each (a source and its arm share the seed). The shifts of the "Exploration of Sequence
# Modeling for Reinforcement Learning" report's section 6.3:
# - level: medium -> expert (hopper, walker2d), and the same with a tenth of the expert episodes
#   (data.episode_fraction: the same tenth in every run), where transfer should matter most;
# - task: hopper-medium -> walker2d-medium (the body carried over, new state and action layers),
#   and the three-task model -> each task (every tensor of that task's member carried over);
# - version: the v5 model finetuned on v4 data of its level, against it evaluated in v4 as is
#   (11_transfer_sources.yaml's eval_envs/).
# 10k finetuning steps with a 1000-step warm-up for every run (a source's own warm-up is 10k of 20k).
#
#   python -m research.campaign run --only 11_transfer_sources 12_transfer
name: transfer
description: >-
  DT (paper config) finetuned for 10k steps from the transfer study's sources against training
  from scratch, three seeds each: medium -> expert (all, and a tenth of the episodes), hopper ->
  walker2d, three tasks -> each, v5 -> v4; evaluated every 2500 steps.
budget: >-
  51 runs of 10k steps (about 20 minutes of a core each in bf16 on a Zen 5 CPU with AVX-512 BF16):
  about 17 hours of a core.
base: dt/base
overrides:
  train.steps: 10000
  train.warmup_steps: 1000
  train.precision: auto
  train.num_threads: 1
  train.checkpoint_every: 1000
evaluation:
  every: 2500
  episodes: 50
  interim_episodes: 20
settings:
  # level shift
  - {name: hopper-expert-from-medium, data.dataset: hopper-expert-v5, train.init_from: "{sweep_dir}/../transfer_sources/runs/hopper-medium/seed={seed}"}
  - {name: hopper-expert-scratch, data.dataset: hopper-expert-v5}
  - {name: walker2d-expert-from-medium, data.dataset: walker2d-expert-v5, train.init_from: "{sweep_dir}/../transfer_sources/runs/walker2d-medium/seed={seed}"}
  - {name: walker2d-expert-scratch, data.dataset: walker2d-expert-v5}
  # small target data
  - {name: hopper-expert-tenth-from-medium, data.dataset: hopper-expert-v5, data.episode_fraction: 0.1, train.init_from: "{sweep_dir}/../transfer_sources/runs/hopper-medium/seed={seed}"}
  - {name: hopper-expert-tenth-scratch, data.dataset: hopper-expert-v5, data.episode_fraction: 0.1}
  - {name: walker2d-expert-tenth-from-medium, data.dataset: walker2d-expert-v5, data.episode_fraction: 0.1, train.init_from: "{sweep_dir}/../transfer_sources/runs/walker2d-medium/seed={seed}"}
  - {name: walker2d-expert-tenth-scratch, data.dataset: walker2d-expert-v5, data.episode_fraction: 0.1}
  # new task
  - {name: walker2d-medium-from-hopper, data.dataset: walker2d-medium-v5, train.init_from: "{sweep_dir}/../transfer_sources/runs/hopper-medium/seed={seed}"}
  - {name: walker2d-medium-scratch, data.dataset: walker2d-medium-v5}
  - {name: hopper-medium-from-three, data.dataset: hopper-medium-v5, train.init_from: "{sweep_dir}/../transfer_sources/runs/three-medium/seed={seed}/models/hopper-medium-v5"}
  - {name: hopper-medium-scratch, data.dataset: hopper-medium-v5}
  - {name: halfcheetah-medium-from-three, data.dataset: halfcheetah-medium-v5, train.init_from: "{sweep_dir}/../transfer_sources/runs/three-medium/seed={seed}/models/halfcheetah-medium-v5"}
  - {name: halfcheetah-medium-scratch, data.dataset: halfcheetah-medium-v5}
  - {name: walker2d-medium-from-three, data.dataset: walker2d-medium-v5, train.init_from: "{sweep_dir}/../transfer_sources/runs/three-medium/seed={seed}/models/walker2d-medium-v5"}
  # version shift
  - {name: hopper-medium-v4-from-v5, data.dataset: hopper-medium-v4, train.init_from: "{sweep_dir}/../transfer_sources/runs/hopper-medium/seed={seed}"}
  - {name: hopper-medium-v4-scratch, data.dataset: hopper-medium-v4}
seeds: [0, 1, 2]
