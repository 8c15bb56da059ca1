"""Environment steps per CPU-second of the Atari behaviour learners on one core: SB3 PPO
and DQN with rl-baselines3-zoo's Atari settings, on ``make_atari_env`` (the DT evaluation settings).

    scripts/share.sh python benchmarks/atari_learner_rate.py ppo --steps 8192
    scripts/share.sh python benchmarks/atari_learner_rate.py ppo --steps 8192 --precision bf16   # seqrl atari learn's CNN in bf16
    scripts/share.sh python benchmarks/atari_learner_rate.py dqn --steps 4000
    scripts/share.sh python benchmarks/atari_learner_rate.py env --steps 4000   # the 8 environments alone

One torch thread. The rate is per CPU-second of this process (user + system), so that it holds on
a machine whose cores other jobs share; the wall rate is printed beside it. PPO: 8 copies, n_steps
128, n_epochs 4, batch 256 (zoo's hyperparams/ppo.yml ``atari``), timed after one warm-up rollout.
DQN: one copy, buffer 100k, batch 32, train_freq 4, gradient_steps 1, target update 1000 (zoo's
hyperparams/dqn.yml ``atari``), with learning starting after 1000 steps instead of 100k, so that
the timed steps are all in the training phase. Breakout, 2026-12-25, on this machine's AMD EPYC
(2 cores, both shared with two background jobs): PPO 196 steps/CPU-s, DQN 60, the environments
alone 1696 (so PPO spends 88% of its time in the network, and a faster emulator would gain at most
about an eighth).
"""

from __future__ import annotations

import argparse
import resource
import time

import numpy as np


def cpu_seconds() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("learner", choices=["ppo", "dqn", "env"])
    parser.add_argument("--steps", type=int, default=8192)
    parser.add_argument("--game", default="breakout")
    parser.add_argument("--precision", choices=["fp32", "bf16"], default="fp32",
                        help="PPO's Nature CNN in bf16 autocast, heads in fp32, as `seqrl atari learn --precision bf16`")
    args = parser.parse_args(argv)

    import torch
    from stable_baselines3 import DQN, PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from seqrl.envs.atari import make_atari_env

    torch.set_num_threads(1)
    copies = 1 if args.learner == "dqn" else 8
    envs = DummyVecEnv([lambda: make_atari_env(args.game) for _ in range(copies)])
    envs.seed(0)
    if args.learner == "env":
        envs.reset()
        rng = np.random.default_rng(0)
        cpu, wall = cpu_seconds(), time.time()
        for _ in range(args.steps // copies):
            envs.step(rng.integers(envs.action_space.n, size=copies))
    else:
        if args.learner == "ppo":
            model = PPO("CnnPolicy", envs, n_steps=128, n_epochs=4, batch_size=256, learning_rate=2.5e-4,
                        clip_range=0.1, ent_coef=0.01, vf_coef=0.5, seed=0, verbose=0)
            warm_up = 1024
            if args.precision == "bf16":
                from seqrl.behaviour.atari_learning import autocast_features

                autocast_features(model.policy)
        else:
            model = DQN("CnnPolicy", envs, buffer_size=100_000, learning_rate=1e-4, batch_size=32, learning_starts=1000,
                        target_update_interval=1000, train_freq=4, gradient_steps=1, exploration_fraction=0.1,
                        exploration_final_eps=0.01, replay_buffer_kwargs=dict(handle_timeout_termination=False),
                        seed=0, verbose=0)
            warm_up = 2000
        model.learn(warm_up)
        cpu, wall = cpu_seconds(), time.time()
        model.learn(args.steps, reset_num_timesteps=False)
    cpu, wall = cpu_seconds() - cpu, time.time() - wall
    print(f"{args.learner} {args.game} ({args.precision}): {args.steps / cpu:.0f} steps per CPU-second, {args.steps / wall:.0f} per "
          f"wall-second ({args.steps} steps)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
