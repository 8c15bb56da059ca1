# DT on seqrl's halfcheetah medium-expert dataset (Gymnasium v5), paper targets [12000, 6000].
base: base.yaml
name: dt-halfcheetah-medium-expert
data:
  dataset: halfcheetah-medium-expert-v5
eval:
  target_returns: [12000, 6000]
