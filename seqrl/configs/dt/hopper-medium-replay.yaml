# DT on seqrl's hopper medium-replay dataset (Gymnasium v5), paper targets [3600, 1800].
base: base.yaml
name: dt-hopper-medium-replay
data:
  dataset: hopper-medium-replay-v5
eval:
  target_returns: [3600, 1800]
