# DT on seqrl's halfcheetah expert dataset (Gymnasium v5), paper targets [12000, 6000].
base: base.yaml
name: dt-halfcheetah-expert
data:
  dataset: halfcheetah-expert-v5
eval:
  target_returns: [12000, 6000]
