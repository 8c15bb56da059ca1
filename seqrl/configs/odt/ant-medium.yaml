# ODT on Ant medium: evaluation RTG 6000 (seqrl.envs.scores, taken from the ODT code). The
# exploration RTG 12000 follows the 2x ratio of the other three tasks; the ODT paper gives
# no Ant value, so treat it as a starting point. Other values: odt-paper.yaml.
base: odt-paper.yaml
data:
  dataset: ant-medium-v5
eval:
  target_returns: [6000]
online:
  exploration_return: 12000
