# DT on seqrl's halfcheetah random dataset (Gymnasium v5), paper targets [12000, 6000].
base: base.yaml
name: dt-halfcheetah-random
data:
  dataset: halfcheetah-random-v5
eval:
  target_returns: [12000, 6000]
