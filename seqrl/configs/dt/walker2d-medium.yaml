# DT on seqrl's walker2d medium dataset (Gymnasium v5), paper targets [5000, 2500].
base: base.yaml
name: dt-walker2d-medium
data:
  dataset: walker2d-medium-v5
eval:
  target_returns: [5000, 2500]
