# ODT on Walker2d medium: evaluation RTG 5000, online (exploration) RTG 10000 (the Survey
# report's Tables 5 and 6, as in the -dt-architecture file); every other value is the ODT paper's, odt-paper.yaml.
base: odt-paper.yaml
data:
  dataset: walker2d-medium-v5
eval:
  target_returns: [5000]
online:
  exploration_return: 10000
