# ODT at the DT's gym size (dt-architecture.yaml) on halfcheetah medium: evaluation RTG 6000,
# exploration RTG 12000 (the Survey report's Tables 5 and 6).
base: dt-architecture.yaml
data:
  dataset: halfcheetah-medium-v5
eval:
  target_returns: [6000]
online:
  exploration_return: 12000
