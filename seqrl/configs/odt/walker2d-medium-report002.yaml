# The ODT setting of report002.yaml on walker2d medium: evaluation RTG 5000,
# exploration RTG 10000 (the report's Tables 5 and 6).
base: report002.yaml
data:
  dataset: walker2d-medium-v5
eval:
  target_returns: [5000]
online:
  exploration_return: 10000
