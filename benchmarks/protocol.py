"""A shortened full protocol, end to end: train, then evaluate 2 targets × N episodes.

The baseline does it as the DT code does: the per-sample ``get_batch`` and the fp32 eager step,
then one episode after another. seqrl does it with its own pieces: ``api.build`` (sampler and
model), ``Trainer.fit`` (logging and checkpoints to a run folder included) at seqrl's fastest
training precision, and the batched evaluator. Hopper episodes run to the time limit
(``terminate_when_unhealthy=False``) so that both sides step the same number of environment
steps whatever their models learnt.
"""

from __future__ import annotations

import tempfile
import time

from benchmarks.baselines import ReferenceBatcher, ReferenceTrainer, serial_evaluate
from benchmarks.common import FULL_LENGTH_EPISODES, Goal, Result, Row, hopper_model, ratio, state_stats, synthetic_hopper
from benchmarks.evaluation import ENV_ID, SEED, TARGETS

PROTOCOL_SIZES = {
    "smoke": dict(transitions=3_000, steps=3, per_target=1, max_len=5),
    "quick": dict(transitions=100_000, steps=30, per_target=2, max_len=100),
    # the paper protocol's proportions (100 episodes per target after every 10k of its 100k steps:
    # 2000 episodes per 100k steps) at a fiftieth of its length: 2000 steps, 20 episodes per target
    "full": dict(transitions=1_000_000, steps=2_000, per_target=20, max_len=1000),
}


def baseline_protocol(dataset, size: str, s: dict) -> float:
    mean, std = state_stats(dataset)
    model = hopper_model(size, predict_state=True, predict_return=True)
    trainer = ReferenceTrainer(model, ReferenceBatcher(dataset, mean, std, model.config.context_length, seed=0))
    start = time.perf_counter()
    for _ in range(s["steps"]):
        trainer.train_step()
    from seqrl.envs.make import env_factory

    env_fn = env_factory(ENV_ID, max_episode_steps=s["max_len"], **FULL_LENGTH_EPISODES)
    targets = [t for t in TARGETS for _ in range(s["per_target"])]
    seeds = [SEED + i for _ in TARGETS for i in range(s["per_target"])]
    serial_evaluate(model, env_fn, targets, seeds, mean, std, 1000.0, s["max_len"])
    return time.perf_counter() - start


def seqrl_protocol(dataset, size: str, s: dict, precision: str, threads: int, run_dir: str) -> float:
    from seqrl import api
    from seqrl.config import load_config
    from seqrl.evaluation.rollout import evaluate
    from seqrl.setup import make_agent
    from seqrl.training.trainer import Trainer

    overrides = [f"train.precision={precision}", f"train.steps={s['steps']}", f"train.num_threads={threads}",
                 "train.device=cpu", "data.dataset=synthetic-hopper", f"train.checkpoint_every={s['steps']}"]
    if size == "smoke":
        overrides += ["model.embed_dim=16", "model.n_layer=1", "model.context_length=5"]
    config = load_config(None, overrides)
    start = time.perf_counter()
    setup = api.build(config, dataset)
    trainer = Trainer(setup.model, config.train, run_dir=run_dir, model_info=setup.model_info, progress=False)

    def run_eval(tr):
        agent = make_agent(tr.model, setup.model_info, tr.device, precision=precision)
        return evaluate(agent, ENV_ID, TARGETS, s["per_target"], s["max_len"], SEED, env_kwargs=FULL_LENGTH_EPISODES).to_dict()

    trainer.fit(setup.sampler, evaluate=run_eval)
    trainer.logger.close()
    return time.perf_counter() - start


def protocol(size: str, threads: int, precision: str = "bf16") -> Result:
    import torch

    torch.set_num_threads(threads)
    s = PROTOCOL_SIZES[size]
    dataset = synthetic_hopper(s["transitions"])
    episodes = s["per_target"] * len(TARGETS)
    result = Result("protocol", f"Shortened full protocol: {s['steps']} training steps, then {len(TARGETS)} targets × "
                    f"{s['per_target']} episodes of {s['max_len']} steps", size, settings=dict(s, precision=precision))
    baseline = baseline_protocol(dataset, size, s)
    with tempfile.TemporaryDirectory(prefix="seqrl-protocol-") as run_dir:
        ours = seqrl_protocol(dataset, size, s, precision, threads, run_dir)
    result.rows.append(Row("reference: fp32 eager + serial evaluation", baseline, "s", 1.0))
    result.rows.append(Row(f"seqrl: {precision} training + batched evaluation", ours, "s", ratio(baseline, ours),
                           "ratio: baseline time / seqrl time"))
    result.goals.append(Goal("shortened full protocol wall time", "≤ 1/3 of the baseline protocol",
                             f"{ours / baseline:.2f} of the baseline ({ours:.0f} s vs {baseline:.0f} s; {episodes} episodes)",
                             ours <= baseline / 3 if size != "smoke" else None))
    return result
