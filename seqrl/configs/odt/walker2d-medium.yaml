# ODT on Walker2d medium: evaluation RTG 5000, online (exploration) RTG 10000, the ODT settings of
# report002.yaml. Other values: odt-paper.yaml.
base: odt-paper.yaml
data:
  dataset: walker2d-medium-v5
eval:
  target_returns: [5000]
online:
  exploration_return: 10000
