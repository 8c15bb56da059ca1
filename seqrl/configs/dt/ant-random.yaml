# DT on seqrl's ant random dataset (Gymnasium v5), paper targets [6000, 3600].
base: base.yaml
name: dt-ant-random
data:
  dataset: ant-random-v5
eval:
  target_returns: [6000, 3600]
