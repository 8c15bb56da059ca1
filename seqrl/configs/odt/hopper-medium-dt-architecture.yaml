# ODT at the DT's gym size (dt-architecture.yaml) on hopper medium: evaluation RTG 3600,
# exploration RTG 7200 (the Survey report's Tables 5 and 6).
base: dt-architecture.yaml
data:
  dataset: hopper-medium-v5
eval:
  target_returns: [3600]
online:
  exploration_return: 7200
