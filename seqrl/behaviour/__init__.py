"""The behaviour agents whose play becomes seqrl's datasets: SAC runs on MuJoCo and the policies
shipped from them (``sac*``, ``ship``, ``policies``, ``shipped``), and the logged PPO learning
runs on Atari (``atari_*``). ``seqrl.collection`` makes the datasets from them."""
