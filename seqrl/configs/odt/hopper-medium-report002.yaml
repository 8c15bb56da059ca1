# The ODT setting of report002.yaml on hopper medium: evaluation RTG 3600,
# exploration RTG 7200 (the report's Tables 5 and 6).
base: report002.yaml
data:
  dataset: hopper-medium-v5
eval:
  target_returns: [3600]
online:
  exploration_return: 7200
