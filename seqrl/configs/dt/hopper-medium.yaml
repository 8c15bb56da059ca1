# DT on seqrl's hopper medium dataset (Gymnasium v5), paper targets [3600, 1800].
base: base.yaml
name: dt-hopper-medium
data:
  dataset: hopper-medium-v5
eval:
  target_returns: [3600, 1800]
