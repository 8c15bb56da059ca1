# DT on seqrl's ant expert dataset (Gymnasium v5), paper targets [6000, 3600].
base: base.yaml
name: dt-ant-expert
data:
  dataset: ant-expert-v5
eval:
  target_returns: [6000, 3600]
