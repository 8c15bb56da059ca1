# DT on seqrl's ant medium-expert dataset (Gymnasium v5), paper targets [6000, 3600].
base: base.yaml
name: dt-ant-medium-expert
data:
  dataset: ant-medium-expert-v5
eval:
  target_returns: [6000, 3600]
