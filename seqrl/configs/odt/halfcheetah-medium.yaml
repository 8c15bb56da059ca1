# ODT on HalfCheetah medium: evaluation RTG 6000, online (exploration) RTG 12000, the ODT settings
# of report002.yaml. Other values: odt-paper.yaml.
base: odt-paper.yaml
data:
  dataset: halfcheetah-medium-v5
eval:
  target_returns: [6000]
online:
  exploration_return: 12000
