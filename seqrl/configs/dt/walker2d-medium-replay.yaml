# DT on seqrl's walker2d medium-replay dataset (Gymnasium v5), paper targets [5000, 2500].
base: base.yaml
name: dt-walker2d-medium-replay
data:
  dataset: walker2d-medium-replay-v5
eval:
  target_returns: [5000, 2500]
