"""learning: the normalized score the DT reaches after a fixed short budget, over several seeds.

Speed benchmarks cannot see a change that makes the model learn less per update; this one can.
The setting is the one where seqrl's DT was found to learn far less than CORL's DT
(corl-team/CORL, algorithms/offline/dt.py) from the same data: hopper-medium-v5 made from the
shipped policy, the DT paper's gym model and optimiser, 6000 updates of which 1000 warm up, fp32,
one torch thread per run, then 50 episodes at each of the DT paper's targets (3600, 1800) with the
same episode seeds for every run.

The "reference DT" arm is ``benchmarks.learning_ablation.ReferenceDT``, written here to the
description of CORL's DT (batches drawn as CORL draws them, GELU, N(0, 0.02) initialisation with
the attention's input projection Xavier-uniform as in ``nn.MultiheadAttention``), trained with the
same optimiser and budget and evaluated on the same episode seeds by ``evaluate_reference``: the
level seqrl's default is held to is measured in the same run, on the same machine. CORL's own
figures quoted in the DT learning-gap issue (72.3 and 64.3, mean of two seeds) did not reproduce
when CORL's code was run here (docs/results/learning-gap.md),
so they stay as orientation only.
"""

from __future__ import annotations

import time

import numpy as np

from benchmarks.common import Goal, Result, Row

LEARNING_SIZES = {
    "smoke": dict(transitions=2_000, steps=3, warmup=1, episodes=2, max_len=20, tiny=True,
                  arms={"default": (0,), "reference DT": (0,)}),
    "quick": dict(transitions=50_000, steps=500, warmup=100, episodes=5, max_len=1000, tiny=False,
                  arms={"default": (0, 1), "reference DT": (0,)}),
    "full": dict(transitions=1_000_000, steps=6_000, warmup=1_000, episodes=50, max_len=1000, tiny=False,
                 arms={"default": (0, 1, 2), "reference DT": (0, 1, 2), "original initialisation": (0,)}),
}
ARM_OVERRIDES = {"default": [], "original initialisation": ["model.weight_init=original"]}
REFERENCE_ARM = "reference DT"
TARGETS = (3600.0, 1800.0)
# CORL's DT on this data and budget, mean normalized score of seeds 0 and 1 at each target, as the
# DT learning-gap issue reports them (not reproduced by CORL's code run here: orientation only)
CORL_ISSUE_LEVEL = {3600.0: 72.3, 1800.0: 64.3}
# single runs at this budget spread by 8 to 19 normalized points across seeds (research/results/
# learning-gap/): the default may fall short of the reference's mean by two standard errors of the
# difference of the two means (about 24 points with three seeds each), and by at least TOLERANCE,
# so that the goal fails for a real slowdown (the issue's was about 30 points), not for seed luck
TOLERANCE = 10.0


def allowed_shortfall(default_scores: list[float], reference_scores: list[float]) -> float:
    """How far the default's mean may fall below the reference's: two standard errors of the
    difference of the means (sample std of each arm's seeds), at least ``TOLERANCE``."""
    def variance_of_mean(scores):
        return float(np.var(scores, ddof=1)) / len(scores) if len(scores) > 1 else 0.0

    return max(TOLERANCE, 2.0 * float(np.sqrt(variance_of_mean(default_scores) + variance_of_mean(reference_scores))))


def _train_one(arm: str, seed: int, size: str, dataset_path: str, run_dir: str) -> dict:
    """One run (in its own process): train, evaluate; a record entry per target (return, normalized
    score, length), the last loss and the seconds it took."""
    if arm == REFERENCE_ARM:
        return _train_reference(seed, size, dataset_path)

    from seqrl import api
    from seqrl.config import load_config
    from seqrl.data.formats import load_dataset

    s = LEARNING_SIZES[size]
    overrides = [f"train.seed={seed}", f"train.steps={s['steps']}", f"train.warmup_steps={s['warmup']}",
                 "train.num_threads=1", "train.device=cpu", "train.precision=fp32", "eval.precision=fp32",
                 f"train.checkpoint_every={s['steps']}",
                 f"eval.episodes={s['episodes']}", f"eval.max_episode_steps={s['max_len']}",
                 f"eval.target_returns={list(TARGETS)}", "data.dataset=unused", *ARM_OVERRIDES[arm]]
    if s["tiny"]:
        overrides += ["model.embed_dim=16", "model.n_layer=1", "model.context_length=5"]
    start = time.perf_counter()
    api.train(load_config(None, overrides), run_dir=run_dir, progress=False, dataset=load_dataset(dataset_path))
    return dict(run_record(run_dir, s["steps"]), seconds=time.perf_counter() - start)


def run_record(run_dir, steps: int) -> dict:
    """A record entry per target (return, normalized score, length) of a seqrl run folder's
    evaluation at ``steps``, and its last training loss (the mean of the last five logged)."""
    import json
    from pathlib import Path

    from seqrl.evaluation.rollout import load_eval_result

    rows = [json.loads(line) for line in (Path(run_dir) / "metrics.jsonl").read_text().splitlines()]
    losses = [r["action_loss"] for r in rows if r.get("kind") == "train" and "action_loss" in r]
    final = load_eval_result(Path(run_dir) / "eval" / f"step_{steps:08d}.json")
    summaries = {float(sm["target_return"]): sm for sm in final.summaries}
    return {"targets": {t: {"return_mean": sm["return_mean"], "return_std": sm["return_std"],
                            "normalized": sm["normalized_mean"], "length": sm["length_mean"]} for t, sm in summaries.items()},
            "loss": float(np.mean(losses[-5:])) if losses else float("nan")}


def _train_reference(seed: int, size: str, dataset_path: str) -> dict:
    import torch

    from seqrl.data.formats import load_dataset

    from benchmarks.learning_ablation import Arm, Windows, train_arm

    s = LEARNING_SIZES[size]
    torch.set_num_threads(1)
    start = time.perf_counter()
    windows = Windows(load_dataset(dataset_path))
    _, model, loss = train_arm(Arm("reference", "reference", "gelu", qkv_init="xavier"), seed, windows, (), [],
                               steps=s["steps"], warmup=s["warmup"])
    targets = {target: evaluate_reference(model, windows, target, s["episodes"], s["max_len"]) for target in TARGETS}
    return {"targets": targets, "loss": loss, "seconds": time.perf_counter() - start}


def evaluate_reference(model, windows, target: float, episodes: int, max_len: int, seed: int = 1_000_000):
    """The return and normalized score of ``episodes`` episodes, all stepped as one batch: episode i
    resets with ``seed + i`` (as seqrl's evaluator), the action is read after the last state of the
    window of the last K steps (no padding before step K, as in CORL's evaluation loop).
    Returns a run record's target entry: return mean and std, normalized mean, mean length."""
    import gymnasium as gym
    import torch

    from seqrl.envs.scores import normalized_score

    from benchmarks.learning_ablation import K, RETURN_SCALE

    env_id = windows.dataset.env_id or "Hopper-v5"
    envs = [gym.make(env_id) for _ in range(episodes)]
    S, A = windows.states.shape[1], windows.dataset.actions.shape[1]
    states, actions = np.zeros((episodes, max_len + 1, S), np.float32), np.zeros((episodes, max_len, A), np.float32)
    rtg = np.zeros((episodes, max_len + 1, 1), np.float32)
    states[:, 0] = (np.stack([env.reset(seed=seed + i)[0] for i, env in enumerate(envs)]) - windows.mean) / windows.std
    rtg[:, 0] = target / RETURN_SCALE
    returns, lengths, running = np.zeros(episodes), np.zeros(episodes), np.ones(episodes, bool)
    model.eval()
    for t in range(max_len):
        window = slice(max(0, t + 1 - K), t + 1)
        timesteps = torch.arange(window.start, window.stop)[None].expand(episodes, -1)
        with torch.no_grad():
            action = model(torch.from_numpy(states[:, window]), torch.from_numpy(actions[:, window]),
                           torch.from_numpy(rtg[:, window]), timesteps,
                           torch.ones(timesteps.shape, dtype=torch.bool))[:, -1].numpy()
        for i in np.flatnonzero(running):
            observation, reward, terminated, truncated, _ = envs[i].step(action[i])
            returns[i] += reward
            lengths[i] += 1
            actions[i, t] = action[i]
            states[i, t + 1] = (observation - windows.mean) / windows.std
            rtg[i, t + 1] = rtg[i, t] - reward / RETURN_SCALE
            running[i] = not (terminated or truncated)
        if not running.any():
            break
    scores = np.array([normalized_score(env_id, r) for r in returns], dtype=float)
    return {"return_mean": float(returns.mean()), "return_std": float(returns.std()),
            "normalized": float(scores.mean()), "length": float(lengths.mean())}


def learning(size: str, threads: int, dataset_spec: str | None = None) -> Result:
    import multiprocessing
    import tempfile
    from concurrent.futures import ProcessPoolExecutor

    from benchmarks.training import _quality_dataset

    s = LEARNING_SIZES[size]
    settings = {k: v for k, v in s.items() if k != "arms"}
    settings["arms"] = {arm: list(seeds) for arm, seeds in s["arms"].items()}
    result = Result("learning", "DT learning: normalized score after a short fixed budget, several seeds "
                    "(hopper-medium-v5, 6000 updates)", size, settings=settings)
    workers = max(1, min(threads, 2))
    with tempfile.TemporaryDirectory(prefix="seqrl-learning-") as tmp:
        dataset_path = _quality_dataset(dataset_spec, s["transitions"], tmp)
        jobs = [(arm, seed) for arm, seeds in s["arms"].items() for seed in seeds]
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = {job: pool.submit(_train_one, *job, size, dataset_path, f"{tmp}/{job[0]}-{job[1]}".replace(" ", "_"))
                       for job in jobs}
            runs = {job: f.result() for job, f in futures.items()}
    result.settings["workers"] = workers
    seed_scores = {}  # (arm, target) -> each seed's mean normalized score
    for arm, seeds in s["arms"].items():
        for target in TARGETS:
            means = seed_scores[(arm, target)] = [runs[(arm, seed)]["targets"][target]["normalized"] for seed in seeds]
            per_seed = ", ".join(f"seed {seed}: {m:.1f}" for seed, m in zip(seeds, means))
            spread = f"std across seeds {np.std(means):.1f}; " if len(means) > 1 else ""
            result.rows.append(Row(f"{arm}, target {target:g}: normalized score, mean of {len(seeds)} seed(s)",
                                   float(np.mean(means)), "score", None, spread + per_seed))
        losses = [runs[(arm, seed)]["loss"] for seed in seeds]
        result.rows.append(Row(f"{arm}: action loss, last 500 updates", float(np.mean(losses)), "MSE", None,
                               ", ".join(f"seed {seed}: {v:.4f}" for seed, v in zip(seeds, losses))))
    for (arm, seed), run in runs.items():
        result.notes.append(f"{arm}, seed {seed}: {run['seconds']:.0f} s ({workers} runs side by side, one thread each)")
    for target in TARGETS:
        ours, theirs = seed_scores[("default", target)], seed_scores.get((REFERENCE_ARM, target))
        mean = float(np.mean(ours))
        if theirs is None:
            bar, met = "≥ the reference DT's level", None
        else:
            reference, shortfall = float(np.mean(theirs)), allowed_shortfall(ours, theirs)
            bar = f"≥ the reference DT's {reference:.1f} (this run) − {shortfall:.1f} (two standard errors, at least {TOLERANCE:g})"
            met = bool(mean >= reference - shortfall) if size == "full" else None
        result.goals.append(Goal(f"DT normalized score after {s['steps']} updates, target {target:g}",
                                 f"{bar}; CORL's figure in the issue: {CORL_ISSUE_LEVEL[target]}",
                                 f"{mean:.1f} (mean of {len(s['arms']['default'])} seeds)", met))
    return result
