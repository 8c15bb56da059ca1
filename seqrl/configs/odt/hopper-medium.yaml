# ODT on Hopper medium: evaluation RTG 3600, online (exploration) RTG 7200 (the ODT paper's
# code, facebookresearch/online-dt, its hopper-medium settings).
base: odt-paper.yaml
data:
  dataset: hopper-medium-v5
eval:
  target_returns: [3600]
online:
  exploration_return: 7200
