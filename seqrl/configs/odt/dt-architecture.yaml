# ODT at the Decision Transformer's gym size, the setting of the "Survey on Reinforcement Learning via
# Sequence Modeling using Decision Transformer" report (its Tables 5-9): the original DT's
# architecture for both phases (3 layers, 1 head, embedding 128, K = 20, ReLU, lr 1e-4, batch 8),
# 300 updates between rollouts, a replay buffer of 1000 trajectories, target entropy -dim(A),
# "5 training epochs" of pretraining (read as the ODT code's pretraining iterations of 5000
# updates: 25000 updates) and 100 rounds of online finetuning. Return conditioning per task: the
# <task>-medium-dt-architecture files beside this one. 100 evaluation episodes, as the report's
# variance study uses. Values the report does not give (warm-up, weight decay, clip, temperature)
# are the ODT code's (odt-paper.yaml). The report ran the ODT code itself, so the optimiser is its
# LAMB, evaluation (and exploration) condition on the last 5 steps and the model has no timestep
# embedding, as there. With AdamW, the full K and a timestep embedding instead:
# train.optimizer=adamw eval.context_length=null model.timestep_embedding=true.
name: odt-dt-architecture
data:
  dataset: hopper-medium-v5
  return_scale: 1000.0
model:
  action_head: tanh_gaussian
  embed_dim: 128
  n_layer: 3
  n_head: 1
  context_length: 20
  dropout: 0.1
  activation: relu
  timestep_embedding: false   # the ODT code's model has none (main.py --ordering 0)
train:
  batch_size: 8
  optimizer: lamb
  learning_rate: 1.0e-4
  weight_decay: 5.0e-4
  warmup_steps: 10000
  grad_clip: 0.25
  log_every: 100
  checkpoint_every: 5000
eval:
  episodes: 100
  context_length: 5           # the ODT code's eval_context_length
online:
  pretrain_updates: 25000
  rounds: 100
  updates_per_round: 300
  episodes_per_round: 1
  eval_every: 10
  buffer_size: 1000
  init_temperature: 0.1
  target_entropy: null
  temperature_lr: 1.0e-4
