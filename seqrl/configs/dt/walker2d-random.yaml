# DT on seqrl's walker2d random dataset (Gymnasium v5), paper targets [5000, 2500].
base: base.yaml
name: dt-walker2d-random
data:
  dataset: walker2d-random-v5
eval:
  target_returns: [5000, 2500]
