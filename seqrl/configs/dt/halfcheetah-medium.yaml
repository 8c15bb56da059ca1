# DT on seqrl's halfcheetah medium dataset (Gymnasium v5), paper targets [12000, 6000].
base: base.yaml
name: dt-halfcheetah-medium
data:
  dataset: halfcheetah-medium-v5
eval:
  target_returns: [12000, 6000]
