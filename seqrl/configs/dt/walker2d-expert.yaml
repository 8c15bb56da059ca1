# DT on seqrl's walker2d expert dataset (Gymnasium v5), paper targets [5000, 2500].
base: base.yaml
name: dt-walker2d-expert
data:
  dataset: walker2d-expert-v5
eval:
  target_returns: [5000, 2500]
