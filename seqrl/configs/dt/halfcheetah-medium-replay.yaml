# DT on seqrl's halfcheetah medium-replay dataset (Gymnasium v5), paper targets [12000, 6000].
base: base.yaml
name: dt-halfcheetah-medium-replay
data:
  dataset: halfcheetah-medium-replay-v5
eval:
  target_returns: [12000, 6000]
