# DT on seqrl's ant medium dataset (Gymnasium v5), paper targets [6000, 3600].
base: base.yaml
name: dt-ant-medium
data:
  dataset: ant-medium-v5
eval:
  target_returns: [6000, 3600]
