# Online Decision Transformer with the defaults of the ODT paper's code (Zheng et al. 2022,
# facebookresearch/online-dt main.py and its hopper-medium command line). The per-task files
# beside this one set the dataset and the two return targets; the values here are the hopper-medium
# ones, used for every task.
#
#   seqrl finetune odt/hopper-medium            (pretrain 5000 updates, then 1500 rounds)
#   seqrl finetune odt/hopper-medium --from runs/<offline run>/model online.pretrain_updates=0
#
# As the ODT code: LAMB (seqrl.training.lamb), evaluation and exploration on the last 5 steps of
# the K = 20 window. Departure: the entropy term averages over real steps only (padding excluded).
# train.steps is not used: a run is online.pretrain_updates + online.rounds * online.updates_per_round
# updates.
name: odt
data:
  dataset: hopper-medium-v5
  return_scale: 1000.0        # reward scale 0.001
model:
  action_head: tanh_gaussian  # ODT's stochastic policy
  embed_dim: 512
  n_layer: 4
  n_head: 4
  context_length: 20          # K
  dropout: 0.1
  activation: relu
  timestep_embedding: false   # the ODT code's model has none (main.py --ordering 0)
train:
  batch_size: 256
  optimizer: lamb             # the ODT code's
  learning_rate: 1.0e-4
  weight_decay: 5.0e-4
  warmup_steps: 10000         # linear, over pretraining and finetuning together
  grad_clip: 0.25
  log_every: 100
  checkpoint_every: 5000
eval:
  episodes: 10                # the ODT code's num_eval_episodes
  context_length: 5           # the ODT code's eval_context_length
online:
  pretrain_updates: 5000
  rounds: 1500
  updates_per_round: 300
  episodes_per_round: 1
  eval_every: 10
  buffer_size: 1000           # trajectories
  init_temperature: 0.1
  target_entropy: null        # -dim(A)
  temperature_lr: 1.0e-4      # Adam
