# ODT at the DT's gym size (dt-architecture.yaml) on walker2d medium: evaluation RTG 5000,
# exploration RTG 10000 (the Survey report's Tables 5 and 6).
base: dt-architecture.yaml
data:
  dataset: walker2d-medium-v5
eval:
  target_returns: [5000]
online:
  exploration_return: 10000
