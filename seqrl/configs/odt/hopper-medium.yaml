# ODT on Hopper medium: evaluation RTG 3600, online (exploration) RTG 7200 (reference-facts.md,
# ODT paper code defaults for hopper-medium).
base: odt-paper.yaml
data:
  dataset: hopper-medium-v5
eval:
  target_returns: [3600]
online:
  exploration_return: 7200
