"""Evaluation env-steps/s: seqrl's batched evaluator against serial evaluation and bare stepping.

Every variant plays the same episodes (targets 3600 and 1800, the same reset seeds) of Hopper-v5
with the DT paper's model, its window recomputed in full at every step. Hopper is made with
``terminate_when_unhealthy=False``, so each episode runs to the time limit and every variant
steps exactly episodes × max_len environment steps (the serial baseline plays the first few
episodes only: its rate does not depend on how many it plays). Wall time includes making the
environments.
"""

from __future__ import annotations

import time

import numpy as np

from benchmarks.baselines import serial_evaluate
from benchmarks.common import FULL_LENGTH_EPISODES, Goal, Result, Row, hopper_model, ratio

ENV_ID = "Hopper-v5"
TARGETS = (3600.0, 1800.0)
SEED = 1_000_000
EVAL_SIZES = {
    "smoke": dict(per_target=2, max_len=8, serial=1, compile=False),
    "quick": dict(per_target=10, max_len=60, serial=2, compile=False),
    "full": dict(per_target=50, max_len=1000, serial=4, compile=True),
}


class FullForward:
    """A model whose ``predict_last_action`` runs every token through every block (as before the
    last-block saving), to measure what that saving brings."""

    def __init__(self, model):
        self.model = model
        self.config = model.config
        self.act = model.act
        self.embed_tokens = model.embed_tokens

    def eval(self):
        self.model.eval()
        return self

    def predict_last_action(self, states, actions, returns_to_go, timesteps, mask=None, tokens=None):
        import torch

        with torch.no_grad():
            h = self.model.gpt(self.model.sequence(tokens))  # (B, T, C): every token
            return self.model.action_head(h[:, self.model._positions(tokens.shape[1], h.device)["action"][-1]])


class Compiled(FullForward):
    """``predict_last_action`` through ``torch.compile`` (dynamic shapes: the window grows and
    finished episodes leave the batch)."""

    def __init__(self, model):
        import torch

        super().__init__(model)
        self._compiled = torch.compile(model.predict_last_action, dynamic=True)

    def predict_last_action(self, *args, **kwargs):
        return self._compiled(*args, **kwargs)


def batched(model, per_target: int, max_len: int, vector_env: str = "sync", precision: str = "fp32"):
    from seqrl.evaluation.agent import DTAgent
    from seqrl.evaluation.rollout import evaluate

    obs_dim = model.config.observation_shape[0]
    agent = DTAgent(model, np.zeros(obs_dim, np.float32), np.ones(obs_dim, np.float32), 1000.0, precision=precision)
    start = time.perf_counter()
    result = evaluate(agent, ENV_ID, TARGETS, per_target, max_len, SEED, vector_env, env_kwargs=FULL_LENGTH_EPISODES)
    seconds = time.perf_counter() - start
    returns = [e["return"] for e in result.episodes]
    return result.env_steps, seconds, returns


def serial(model, episodes: int, max_len: int):
    from seqrl.envs.make import env_factory

    obs_dim = model.config.observation_shape[0]
    env_fn = env_factory(ENV_ID, max_episode_steps=max_len, **FULL_LENGTH_EPISODES)
    start = time.perf_counter()
    out = serial_evaluate(model, env_fn, [TARGETS[0]] * episodes, [SEED + i for i in range(episodes)],
                          np.zeros(obs_dim, np.float32), np.ones(obs_dim, np.float32), 1000.0, max_len)
    seconds = time.perf_counter() - start
    return sum(int(e["length"]) for e in out), seconds, [e["return"] for e in out]


def no_model(episodes: int, max_len: int, vector_env: str):
    """The same vector env stepped with zero actions: what evaluation costs with a free policy."""
    from seqrl.envs.make import env_factory, make_vector_env

    start = time.perf_counter()
    envs = make_vector_env(env_factory(ENV_ID, max_episode_steps=max_len, **FULL_LENGTH_EPISODES), episodes, vector_env)
    envs.reset(seed=[SEED + i for i in range(episodes)])
    actions = np.zeros((episodes, *envs.single_action_space.shape), dtype=envs.single_action_space.dtype)
    for _ in range(max_len):
        envs.step(actions)
    envs.close()
    return episodes * max_len, time.perf_counter() - start


def eval_speed(size: str, threads: int) -> Result:
    import torch

    torch.set_num_threads(threads)
    s = EVAL_SIZES[size]
    episodes = s["per_target"] * len(TARGETS)
    model = hopper_model(size).eval()
    result = Result("eval-speed", f"Evaluation env-steps/s: {episodes} Hopper episodes of {s['max_len']} steps, "
                    "exact window recomputation", size, settings=dict(s, episodes=episodes))

    steps, seconds, serial_returns = serial(model, s["serial"], s["max_len"])
    serial_rate = steps / seconds
    result.rows.append(Row(f"reference: serial, episode by episode ({s['serial']} episodes)", serial_rate, "env-steps/s", 1.0))

    exact = {}
    variants = [
        ("seqrl: batched, sync vector env, fp32", lambda: batched(model, s["per_target"], s["max_len"], "sync")),
        ("seqrl: batched, async vector env, fp32", lambda: batched(model, s["per_target"], s["max_len"], "async")),
        ("seqrl: batched, pipelined (two groups, env worker processes), fp32",
         lambda: batched(model, s["per_target"], s["max_len"], "pipelined")),
        ("seqrl: batched, sync, fp32, full forward (without the last-block saving)",
         lambda: batched(FullForward(model), s["per_target"], s["max_len"], "sync")),
    ]
    if s["compile"]:
        compiled = Compiled(model)
        # compile for every window length first (1..K steps): that cost is paid once per process
        warmup_len = model.config.context_length + 2
        _, seconds, _ = batched(compiled, s["per_target"], warmup_len)
        result.notes.append(f"torch.compile: the first {warmup_len}-step evaluation (compilation) took {seconds:.0f} s, "
                            "left out of its rate")
        variants.append(("seqrl: batched, sync, fp32, torch.compile", lambda: batched(compiled, s["per_target"], s["max_len"])))
    for label, run in variants:
        steps, seconds, returns = run()
        exact[label] = steps / seconds
        result.rows.append(Row(label, steps / seconds, "env-steps/s", ratio(steps / seconds, serial_rate)))
        if label == variants[0][0]:
            # the serial episodes are the first episodes of the batched run (same target and seeds)
            diff = float(np.max(np.abs(np.asarray(returns[: s["serial"]]) - np.asarray(serial_returns))))
            result.notes.append(f"serial and batched returns of the same {s['serial']} episodes differ by at most {diff:.2e}")
    bf16 = {}
    for mode in ("sync", "pipelined"):
        steps, seconds, _ = batched(model, s["per_target"], s["max_len"], mode, precision="bf16")
        label = f"seqrl: batched, {mode}, bf16 autocast (changes the numerics)"
        bf16[label] = steps / seconds
        result.rows.append(Row(label, steps / seconds, "env-steps/s", ratio(steps / seconds, serial_rate)))

    bare = {}
    for mode in ("sync", "async"):
        steps, seconds = no_model(episodes, s["max_len"], mode)
        bare[mode] = steps / seconds
        result.rows.append(Row(f"no model: {episodes} envs stepped, {mode} vector env", bare[mode], "env-steps/s",
                               ratio(bare[mode], serial_rate)))

    # bf16 inference counts once the quality check has shown it keeps the returns
    quality = bf16_inference_checked()
    candidates = {**exact, **(bf16 if quality else {})}
    best = max(candidates, key=candidates.get)
    mode = "async" if "async" in best else "sync"  # pipelined steps its envs as sync vector envs do
    speedup, gap = candidates[best] / serial_rate, bare[mode] / candidates[best]
    measured = size != "smoke"
    result.goals.append(Goal(f"evaluation env-steps/s, {episodes} Hopper episodes, exact", "≥ 10× serial evaluation",
                             f"{speedup:.1f}× ({best})", speedup >= 10 if measured else None))
    result.goals.append(Goal("evaluation vs stepping the same envs with no model", "within 2× (no-model rate / evaluator rate ≤ 2)",
                             f"{gap:.1f}× slower than no model ({best}; {mode} vector env)", gap <= 2 if measured else None))
    result.notes.append("bf16 rows " + (f"count for the goals: {quality}" if quality else
                        "do not count for the goals: no full-size bf16-quality result shows bf16 inference keeps the returns"))
    return result


def bf16_inference_checked() -> str | None:
    """Where bf16 inference was shown to keep the evaluation returns (a judged, passed goal of the
    stored full-size bf16-quality result), or None."""
    import json
    from pathlib import Path

    path = Path(__file__).with_name("results") / "bf16-quality.json"
    if not path.exists():
        return None
    stored = json.loads(path.read_text())
    for goal in stored.get("goals", []):
        if goal["figure"].startswith("bf16 inference") and goal["met"] is True and stored.get("size") == "full":
            return f"bf16-quality ({stored['machine'].get('date')}) found bf16 inference within noise of fp32"
    return None


# ----------------------------------------------------------------------------------------------
# what users run: a trained model, episodes that end early, the paper's two targets

REAL_SIZES = {
    "smoke": dict(per_target=3, max_len=20, serial=1, transitions=2_000, steps=3, tiny=True),
    "quick": dict(per_target=20, max_len=1000, serial=2, transitions=20_000, steps=300, tiny=False),
    "full": dict(per_target=100, max_len=1000, serial=10, transitions=1_000_000, steps=6_000, tiny=False),
}
REAL_MODEL_ENV = "SEQRL_BENCH_EVAL_MODEL"  # a run folder or model folder trained on hopper-medium-v5


def real_model(size: str, tmp: str):
    """The model to evaluate: $SEQRL_BENCH_EVAL_MODEL if set, else one trained here for a short
    budget on hopper-medium-v5 (made from the shipped policy). (model, info, where it came from)."""
    import os
    from pathlib import Path

    from seqrl.training.checkpoint import load_model

    path = os.environ.get(REAL_MODEL_ENV)
    if path is None:
        path = str(_train_short(size, tmp))
        source = f"trained here: {REAL_SIZES[size]['steps']} updates on {REAL_SIZES[size]['transitions']} transitions"
    else:
        source = path
    folder = Path(path) / "model" if (Path(path) / "model" / "model.json").exists() else Path(path)
    model, info = load_model(folder)
    info.setdefault("return_scale", 1000.0)
    return model.eval(), info, source


def _train_short(size: str, tmp: str):
    from benchmarks.training import _quality_dataset
    from seqrl import api
    from seqrl.config import load_config
    from seqrl.data.formats import load_dataset

    s = REAL_SIZES[size]
    overrides = [f"train.steps={s['steps']}", f"train.warmup_steps={max(1, s['steps'] // 6)}", "train.num_threads=1",
                 "train.device=cpu", f"train.checkpoint_every={s['steps']}", "eval.episodes=1", "eval.max_episode_steps=5",
                 "data.dataset=unused"]
    if s["tiny"]:
        overrides += ["model.embed_dim=16", "model.n_layer=1", "model.context_length=5"]
    dataset = load_dataset(_quality_dataset(None, s["transitions"], tmp))
    return api.train(load_config(None, overrides), run_dir=f"{tmp}/run", progress=False, dataset=dataset).run_dir


def real_batched(model, info, s, vector_env: str, precision: str = "fp32", every_copy: bool = False):
    """seqrl's evaluator on the real workload; ``every_copy``: one Gymnasium vector env of every
    episode, all stepped to the end (the evaluator before it refilled the slots of finished episodes)."""
    from seqrl.setup import make_agent
    from seqrl.envs.make import env_factory, make_vector_env
    from seqrl.evaluation.rollout import run_episodes

    agent = make_agent(model, info, "cpu", precision=precision)
    targets = np.repeat(np.asarray(TARGETS), s["per_target"])
    seeds = [SEED + i for _ in TARGETS for i in range(s["per_target"])]
    env_fn = env_factory(ENV_ID, max_episode_steps=s["max_len"])
    start = time.perf_counter()
    envs = make_vector_env(env_fn, len(seeds)) if every_copy else None
    try:
        out = run_episodes(agent, env_fn, targets, seeds, s["max_len"], vector_env, envs=envs)
    finally:
        if envs is not None:
            envs.close()
    return out, time.perf_counter() - start


def real_alone(model, info, s, precision: str):
    """seqrl's evaluator on each of the first ``serial`` episodes of each target played alone:
    (returns, lengths), in the order of ``real_batched``'s first episodes of each target."""
    from seqrl.setup import make_agent
    from seqrl.envs.make import env_factory
    from seqrl.evaluation.rollout import run_episodes

    env_fn = env_factory(ENV_ID, max_episode_steps=s["max_len"])
    runs = [run_episodes(make_agent(model, info, "cpu", precision=precision), env_fn, [t], [SEED + i], s["max_len"], "sync")
            for t in TARGETS for i in range(s["serial"])]
    return np.array([r.returns[0] for r in runs]), np.array([r.lengths[0] for r in runs])


def real_serial(model, info, s):
    """The serial evaluator on the first ``serial`` episodes of each target."""
    from seqrl.envs.make import env_factory

    targets = [t for t in TARGETS for _ in range(s["serial"])]
    seeds = [SEED + i for _ in TARGETS for i in range(s["serial"])]
    env_fn = env_factory(ENV_ID, max_episode_steps=s["max_len"])
    start = time.perf_counter()
    out = serial_evaluate(model, env_fn, targets, seeds, info.get("state_mean"), info.get("state_std"), info["return_scale"],
                          s["max_len"])
    return out, time.perf_counter() - start


def eval_real(size: str, threads: int) -> Result:
    import tempfile

    import torch

    from seqrl.evaluation.rollout import resolve_vector_env

    torch.set_num_threads(threads)
    s = REAL_SIZES[size]
    with tempfile.TemporaryDirectory(prefix="seqrl-eval-real-") as tmp:
        model, info, source = real_model(size, tmp)
    result = Result("eval-real", f"Evaluation env-steps/s as users run it: a trained hopper-medium-v5 model, {s['per_target']} "
                    "episodes at each of 3600 and 1800, episodes that end early", size, settings=dict(s, model=source))
    serial_out, seconds = real_serial(model, info, s)
    serial_rate = sum(int(e["length"]) for e in serial_out) / seconds
    result.rows.append(Row(f"reference: serial, episode by episode ({len(serial_out)} episodes)", serial_rate, "env-steps/s", 1.0))
    quality = bf16_inference_checked()
    auto = resolve_vector_env("auto")
    variants = [
        ("before: one vector env of every episode, every copy stepped to the end, sync, fp32", dict(vector_env="sync", every_copy=True)),
        ("seqrl: only live episodes step, sync, fp32", dict(vector_env="sync")),
        ("seqrl: pipelined, fp32", dict(vector_env="pipelined")),
        ("seqrl: sync, bf16 autocast", dict(vector_env="sync", precision="bf16")),
        ("seqrl: pipelined, bf16 autocast", dict(vector_env="pipelined", precision="bf16")),
    ]
    counted, alone, identical = {}, {}, []
    first = np.concatenate([np.arange(s["serial"]) + k * s["per_target"] for k in range(len(TARGETS))])
    for label, kwargs in variants:
        out, seconds = real_batched(model, info, s, **kwargs)
        rate = out.env_steps / seconds
        result.rows.append(Row(label, rate, "env-steps/s", ratio(rate, serial_rate),
                               f"{out.env_steps} env steps, mean length {out.lengths.mean():.0f}"))
        if kwargs.get("precision", "fp32") == "fp32" or quality:
            counted[label] = rate
        if label.startswith("seqrl"):  # each of the first episodes as it plays alone, bit for bit
            precision = kwargs.get("precision", "fp32")
            if precision not in alone:
                alone[precision] = real_alone(model, info, s, precision)
            same = int(np.sum((out.returns[first] == alone[precision][0]) & (out.lengths[first] == alone[precision][1])))
            identical.append(same == first.size)
            result.notes.append(f"{label}: {same} of {first.size} episodes identical to the same episode played alone "
                                "(return and length, bit for bit)")
        if label.startswith("seqrl: only live"):
            diff = float(np.max(np.abs(out.returns[first] - [e["return"] for e in serial_out])))
            same = bool(np.array_equal(out.lengths[first], [e["length"] for e in serial_out]))
            result.notes.append(f"serial and seqrl (sync, fp32) on the same {first.size} episodes: returns differ by at most "
                                f"{diff:.2e}, lengths {'equal' if same else 'DIFFER'}")
    best = max(counted, key=counted.get)
    speedup = counted[best] / serial_rate
    result.goals.append(Goal(f"evaluation env-steps/s, trained hopper-medium-v5 model, {2 * s['per_target']} episodes that end early",
                             "≥ 6× serial evaluation", f"{speedup:.1f}× ({best})", speedup >= 6 if size == "full" else None))
    result.goals.append(Goal("evaluation episodes, batched against each played alone", "identical, episode for episode",
                             "identical" if all(identical) else "NOT identical", all(identical) if size == "full" else None))
    result.notes.append(f"eval.vector_env=auto picks '{auto}' here ({threads} torch threads); bf16 rows "
                        + ("count (bf16-quality passed)" if quality else "do not count (no full-size bf16-quality pass)"))
    return result
