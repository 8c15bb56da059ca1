name: dt
output_dir: runs
data:
  dataset: halfcheetah-medium-v5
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
  timestep_embedding: true
  token_order: RSA
  information_integration: false
  action_head: deterministic
  predict_state: false
  predict_return: false
  position_embedding: none
  layer_norm_eps: 1.0e-05
  weight_init: normal
train:
  steps: 50000
  batch_size: 64
  learning_rate: 0.0001
  weight_decay: 0.0001
  betas:
  - 0.9
  - 0.999
  warmup_steps: 10000
  lr_schedule: constant
  optimizer: adamw
  grad_clip: 0.25
  state_loss_weight: 0.0
  return_loss_weight: 0.0
  log_every: 100
  checkpoint_every: 5000
  eval_every: 5000
  eval_at_end: true
  seed: 0
  device: auto
  precision: bf16
  compile: false
  num_threads: 1
eval:
  env_id: null
  episodes: 20
  target_returns: null
  max_episode_steps: 1000
  seed: 1000000
  vector_env: auto
  slots: null
  precision: auto
  deterministic: true
  context_length: null
