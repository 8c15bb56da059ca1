# Decision Transformer, gym locomotion settings of the original code (Chen et al. 2021;
# kzl/decision-transformer gym/experiment.py): embedding 128, 3 layers, 1 head, ReLU MLP 4x,
# dropout 0.1, K=20, batch 64, AdamW lr 1e-4, weight decay 1e-4, 10k warm-up steps then constant,
# gradient clip 0.25, 10 x 10k steps with 100 evaluation episodes per target after each.
name: dt
data:
  return_scale: 1000.0
  timestep_limit: 1000
model:
  embed_dim: 128
  n_layer: 3
  n_head: 1
  context_length: 20
  dropout: 0.1
  activation: relu
  token_order: RSA
train:
  steps: 100000
  batch_size: 64
  learning_rate: 1.0e-4
  weight_decay: 1.0e-4
  warmup_steps: 10000
  grad_clip: 0.25
  eval_every: 10000
  checkpoint_every: 10000
eval:
  episodes: 100
  max_episode_steps: 1000
