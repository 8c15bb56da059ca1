# DT on seqrl's hopper medium-expert dataset (Gymnasium v5), paper targets [3600, 1800].
base: base.yaml
name: dt-hopper-medium-expert
data:
  dataset: hopper-medium-expert-v5
eval:
  target_returns: [3600, 1800]
