# ODT on Atari Pong, the Survey report's setting (Tables 8 and 9): atari-breakout.yaml with
# evaluation RTG 20 and exploration RTG 40. The report keeps K = 20 here (the DT code's Pong
# uses 50 offline). Target entropy 0.5 * log 6 = 0.90 nats for Pong's 6 actions.
base: atari-breakout.yaml
name: odt-atari-pong
data:
  dataset: pong-dqn-replay-v5
  timestep_limit: 4702  # largest timestep 4701 (as atari/pong.yaml)
eval:
  target_returns: [20]
online:
  exploration_return: 40
