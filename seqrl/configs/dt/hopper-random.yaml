# DT on seqrl's hopper random dataset (Gymnasium v5), paper targets [3600, 1800].
base: base.yaml
name: dt-hopper-random
data:
  dataset: hopper-random-v5
eval:
  target_returns: [3600, 1800]
