# DT on seqrl's ant medium-replay dataset (Gymnasium v5), paper targets [6000, 3600].
base: base.yaml
name: dt-ant-medium-replay
data:
  dataset: ant-medium-replay-v5
eval:
  target_returns: [6000, 3600]
