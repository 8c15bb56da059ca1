# ODT on HalfCheetah medium: evaluation RTG 6000, online (exploration) RTG 12000 (the Survey
# report's Tables 5 and 6, as in the -dt-architecture file); every other value is the ODT paper's, odt-paper.yaml.
base: odt-paper.yaml
data:
  dataset: halfcheetah-medium-v5
eval:
  target_returns: [6000]
online:
  exploration_return: 12000
