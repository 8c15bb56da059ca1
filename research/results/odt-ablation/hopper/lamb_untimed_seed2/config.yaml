name: odt-report002
output_dir: runs
data:
  dataset: hopper-medium-v5
  return_scale: 1000.0
  discount: 1.0
  timestep_limit: 1000
  top_fraction: 1.0
model:
  observation_shape:
  - 11
  act_dim: 3
  embed_dim: 128
  n_layer: 3
  n_head: 1
  context_length: 20
  dropout: 0.1
  activation: relu
  timestep_table_size: 1000
  timestep_embedding: false
  token_order: RSA
  information_integration: false
  action_head: tanh_gaussian
  predict_state: false
  predict_return: false
  position_embedding: none
  layer_norm_eps: 1.0e-05
  weight_init: normal
train:
  steps: 100000
  batch_size: 8
  learning_rate: 0.0001
  weight_decay: 0.0005
  betas:
  - 0.9
  - 0.999
  warmup_steps: 10000
  lr_schedule: constant
  optimizer: lamb
  grad_clip: 0.25
  state_loss_weight: 0.0
  return_loss_weight: 0.0
  log_every: 100
  checkpoint_every: 5000
  eval_every: 0
  eval_at_end: true
  seed: 2
  device: auto
  precision: fp32
  compile: false
  num_threads: 1
eval:
  env_id: null
  episodes: 100
  target_returns:
  - 3600.0
  max_episode_steps: 1000
  seed: 1000000
  vector_env: auto
  slots: null
  precision: auto
  deterministic: true
  context_length: 5
online:
  init_from: null
  pretrain_updates: 25000
  rounds: 100
  updates_per_round: 300
  episodes_per_round: 1
  exploration_return: 7200.0
  eval_every: 25
  buffer_size: 1000
  init_temperature: 0.1
  target_entropy: null
  temperature_lr: 0.0001
  entropy_samples: 1
  exploration_seed: 2000000
  eval_both_actions: true
  start_from: runs/odt_ablation/hopper/pretrain_lamb_untimed_seed2
  add_rollouts: true
  checkpoint_every: 10
