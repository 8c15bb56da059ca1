# DT on seqrl's hopper expert dataset (Gymnasium v5), paper targets [3600, 1800].
base: base.yaml
name: dt-hopper-expert
data:
  dataset: hopper-expert-v5
eval:
  target_returns: [3600, 1800]
