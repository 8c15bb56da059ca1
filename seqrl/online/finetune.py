"""Offline-to-online finetuning: the Online Decision Transformer loop (Zheng et al. 2022, Algorithm 1).

    pretrain (optional): online.pretrain_updates updates with the ODT objective on the offline data
    evaluate (round 0: the policy before any online data)
    for round in 1..online.rounds:
        roll out the stochastic policy, conditioned on g_online, in online.episodes_per_round episodes
        relabel the new trajectories with the returns they obtained; add them to the FIFO buffer
        online.updates_per_round updates on windows sampled from the buffer
        every online.eval_every rounds: evaluate, exactly as offline evaluation reports

Everything runs on the offline pieces: the same ``DecisionTransformer`` (with the tanh-Gaussian
head), ``Trainer.fit`` (the one training loop, called once per round), ``DTAgent`` and
``run_episodes``/``evaluate``. A run folder holds ``config.yaml``, ``metrics.jsonl`` (kinds
``train``, ``online`` per round, ``eval``), ``eval/round_*.json``, ``return_vs_samples.png``,
``eval_table.md``, ``pretrained/`` and ``model/``, and ``checkpoints/`` from which ``resume``
continues bit for bit (the round counter, the buffer and the exploration RNG are in them).

Atari (beyond the ODT paper, which finetunes on MuJoCo and AntMaze): a model with the categorical head is already a
stochastic policy; it explores by sampling from its softmax and is trained with
``CategoricalODTObjective``. Frame datasets keep single frames in the replay buffer too (a
round's rollouts are held as the environment's 4-frame stacks, 28 kB a step, only until they are
added), and the environment is made with the dataset's stacking (``env_kwargs`` in the model info).

Choices the ODT code (facebookresearch/online-dt) makes differently are options: ``train.optimizer`` (the ODT code
trains with LAMB, ``seqrl.training.lamb``; default AdamW, as the DT code) and
``eval.context_length`` (the ODT code conditions evaluation and exploration on the last 5 of
K = 20 steps; default the whole K) and ``model.timestep_embedding`` (the ODT code's model adds no
timestep embedding; default on, as the DT code); the odt/dt-architecture and odt-paper configs take the
ODT code's choice for all three.
Departure kept: entropy averaged over real steps only (see ``seqrl.training.odt_objective``).

Per round the run logs (kind ``online``) the exploration return, the temperature, the policy's
NLL, entropy, std and mean-action gap on a fixed-seed buffer batch, and the buffer's return
quartiles; each evaluation runs with the mean and with sampled actions (kinds ``eval`` and
``eval_sampled``, folders ``eval/`` and ``eval_sampled/``; each one row with every target's
figures under ``target_<R>/``, as offline evaluation rows); ``online_rounds.png`` plots them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from seqrl import setup as run_setup
from seqrl.config import STOCHASTIC_HEADS, ConfigError, FinetuneConfig, model_folder
from seqrl.data.dataset import TrajectoryDataset
from seqrl.data.sampling import WindowSampler
from seqrl.envs.make import env_factory, make_vector_env
from seqrl.evaluation.agent import DTAgent
from seqrl.evaluation.rollout import EvalResult, load_eval_result, run_episodes
from seqrl.models.decision_transformer import DecisionTransformer
from seqrl.training.odt_objective import make_odt_objective
from seqrl.online.plots import plot_return_vs_samples, plot_rounds
from seqrl.online.replay import TrajectoryReplay, relabel
from seqrl.training import checkpoint as ckpt
from seqrl.training.trainer import Trainer, batch_to_tensors, check_device
from seqrl.utils.io import atomic_write_text
from seqrl.utils.runs import run_lock


ACTION_MODES = {True: "mean", False: "sampled"}  # eval.deterministic -> the name in logs and folders
STATS_WINDOWS = 256  # buffer windows the per-round policy statistics average over


# ----------------------------------------------------------------------------------------------
# The model


def as_stochastic(model: DecisionTransformer, seed: int = 0) -> DecisionTransformer:
    """The same model with ODT's tanh-Gaussian head (a categorical head is stochastic already).

    A deterministic DT acts with ``tanh(linear(h))``; its linear map becomes the Gaussian's mean,
    so the converted model's deterministic actions are the offline model's. The log-std head
    starts from a fresh (seeded) initialisation.
    """
    head = model.config.action_head
    if head in STOCHASTIC_HEADS:
        return model
    if head != "deterministic":
        raise ConfigError(f"online finetuning needs continuous actions; the checkpoint's action head is '{head}'")
    torch.manual_seed(seed)
    stochastic = DecisionTransformer(dataclasses.replace(model.config, action_head="tanh_gaussian"))
    weights = {k.replace("action_head.linear.", "action_head.mean."): v for k, v in model.state_dict().items()}
    missing, unexpected = stochastic.load_state_dict(weights, strict=False)
    assert not unexpected and all(k.startswith("action_head.log_std.") for k in missing), (missing, unexpected)
    return stochastic.to(next(model.parameters()).device)


def prepare(config: FinetuneConfig, latest_checkpoint: Path | None = None,
            dataset: TrajectoryDataset | None = None) -> run_setup.RunSetup:
    """The run's setup: a fresh model as ``seqrl train`` builds it, the (converted)
    ``online.init_from`` model, or the latest training checkpoint."""
    dataset = dataset if dataset is not None else run_setup.load_dataset(config.data.dataset)
    if latest_checkpoint is None and config.online.init_from is None:
        return run_setup.build(config, dataset)
    source = latest_checkpoint or model_folder(config.online.init_from)
    model, meta = ckpt.load_model(source)
    info = {k: v for k, v in meta.items() if k not in ("format_version", "seqrl_version", "model")}
    env_id = config.eval.env_id or info.get("env_id") or run_setup.infer_env_id(dataset, None)
    run_setup.check_config_env_id(env_id)
    act_dim = run_setup.check_env_matches(env_id, dataset)
    if model.config.observation_shape != dataset.observation_shape or model.config.act_dim != act_dim:
        raise ConfigError(
            f"{source}: the model takes observations {model.config.observation_shape} and {model.config.act_dim} action "
            f"dimensions; {config.data.dataset} and {env_id} have {dataset.observation_shape} and {act_dim}"
        )
    run_setup.check_eval_context(config.eval, model.config)
    if latest_checkpoint is None:
        model = as_stochastic(model, config.train.seed)
        info.update(env_id=env_id, dataset=config.data.dataset, init_from=str(source), experiment=config.to_dict())
        info.setdefault("return_scale", run_setup.return_scale_for(config, env_id))
    return run_setup.assemble(config, dataset, env_id, model, info)


# ----------------------------------------------------------------------------------------------
# The loop's own state


class RoundState:
    """What a checkpoint holds besides the trainer's own state: the phase, the round counter, the
    online sample count, the exploration RNG, the buffer, and the summary of a round whose
    rollouts are collected but whose updates are not finished.

    It is also the batch source the trainer samples from: the offline sampler while pretraining,
    the replay buffer after.
    """

    def __init__(self, sampler: WindowSampler, buffer: TrajectoryReplay, generator: torch.Generator):
        self.sampler = sampler
        self.buffer = buffer
        self.generator = generator
        self.phase = "pretrain"  # then "online", once the round-0 evaluation is done
        self.round = 0  # completed online rounds
        self.env_steps = 0  # online environment steps so far
        self.rollout: dict[str, float] | None = None  # the current round's rollouts, once in the buffer

    def sample(self, batch_size: int | None = None) -> dict[str, np.ndarray]:
        return (self.sampler if self.phase == "pretrain" else self.buffer).sample(batch_size)

    def get_state(self) -> dict[str, Any]:
        state = {
            "phase": self.phase,
            "round": self.round,
            "env_steps": self.env_steps,
            "rollout": self.rollout,
            "sampler": self.sampler.get_state(),
            "generator": self.generator.get_state().numpy(),
        }
        if self.phase == "online":  # before that the buffer is still the one built from the dataset
            state["buffer"] = self.buffer.get_state()
        return state

    def set_state(self, state: dict[str, Any]) -> None:
        self.phase, self.round, self.env_steps = state["phase"], int(state["round"]), int(state["env_steps"])
        self.rollout = state["rollout"]
        self.sampler.set_state(state["sampler"])
        self.generator.set_state(torch.from_numpy(np.asarray(state["generator"], dtype=np.uint8)))
        if "buffer" in state:
            self.buffer.set_state(state["buffer"])


# ----------------------------------------------------------------------------------------------
# finetune


@dataclass
class FinetuneResult:
    run_dir: Path
    evaluations: list[EvalResult]  # every evaluation of the run, round 0 first
    initial: EvalResult | None  # before any online round
    final: EvalResult | None  # after the last round evaluated
    plot: Path | None


def finetune(
    config: FinetuneConfig,
    run_dir: str | Path | None = None,
    resume: bool = False,
    progress: bool = True,
    stop_after_rounds: int | None = None,
    dataset: TrajectoryDataset | None = None,
    log: Callable[[str], None] | None = None,
) -> FinetuneResult:
    """Pretrain (optionally) and finetune online as ``config`` says; ``seqrl finetune`` calls this.

    ``stop_after_rounds`` checkpoints and returns once that many rounds are complete; ``resume``
    continues from the latest checkpoint in ``run_dir`` to the same result an uninterrupted run
    gives.

    ``online.start_from``: a fresh run starts from another run's checkpoint at the end of its
    pretraining (``checkpoints/step_<pretrain_updates>`` of a run made with ``online.rounds=0``, or
    that run's folder): its weights, optimiser state, temperature, buffer and random streams,
    so that arms which differ in one online setting share one pretraining bit for bit. The
    temperature's learning rate is this config's; the optimiser must be the same kind. Round 0
    is evaluated again, with this config's evaluation settings.
    """
    run_dir = run_setup.chosen_run_dir(config, run_dir, resume)
    run_setup.check_run_folder(config, run_dir, resume)
    check_device(config.train.device)
    config = run_setup.with_train_precision(config)
    pointer = run_dir / "checkpoints" / "latest.json"
    latest = ckpt.latest_training_checkpoint(pointer.parent) if resume and pointer.exists() else None
    setup = prepare(config, latest, dataset)
    run_setup.check_batch_memory(config, setup.model.config)
    run_setup.announce_run(run_dir, resume, log)  # once the run can start: not for a dataset that fails to load
    with run_lock(run_dir):
        run_setup.check_run_folder(config, run_dir, resume)  # again: another process may have started in it meanwhile
        atomic_write_text(run_dir / "config.yaml", config.to_yaml())
        return _OnlineRun(config, run_dir, setup, progress).run(stop_after_rounds)


class _OnlineRun:
    def __init__(self, config: FinetuneConfig, run_dir: Path, setup: run_setup.RunSetup, progress: bool):
        self.config, self.online, self.run_dir, self.setup = config, config.online, run_dir, setup
        self.progress = progress
        oc, info, model = config.online, setup.model_info, setup.model
        self.total_updates = oc.pretrain_updates + oc.rounds * oc.updates_per_round
        train_config = dataclasses.replace(config.train, steps=max(1, self.total_updates))
        objective = make_odt_objective(model.config.action_head, model.config.act_dim,
                                       init_temperature=oc.init_temperature, target_entropy=oc.target_entropy,
                                       temperature_lr=oc.temperature_lr, entropy_samples=oc.entropy_samples)
        self.trainer = Trainer(model, train_config, objective, run_dir, info, progress=False)
        self.device = self.trainer.device
        self.exploration_return = (2.0 * max(setup.targets) if oc.exploration_return is None
                                   else oc.exploration_return)
        self.state = self._initial_state()

    # -- pieces ------------------------------------------------------------------------------------
    def _initial_state(self) -> RoundState:
        """The offline sampler the setup built, and the replay buffer filled from the whole dataset
        with the same windows and state statistics."""
        sampler, seed = self.setup.sampler, self.config.train.seed
        buffer = TrajectoryReplay.from_dataset(self.setup.dataset, self.online.buffer_size, sampler.config,
                                               sampler.state_mean, sampler.state_std, seed=seed + 1)
        generator = torch.Generator(device=self.device).manual_seed(self.online.exploration_seed)
        return RoundState(sampler, buffer, generator)

    def _agent(self, deterministic: bool, generator: torch.Generator, precision: str | None = None) -> DTAgent:
        return self.setup.agent(self.trainer.model, self.device, deterministic,
                                precision or self.config.train.precision, generator)

    def _env_kwargs(self) -> dict[str, Any]:
        return dict(self.setup.model_info.get("env_kwargs") or {})  # Atari: the dataset's frame stacking

    def _env_fn(self):
        return env_factory(self.setup.env_id, max_episode_steps=self.config.eval.max_episode_steps, **self._env_kwargs())

    def _collect(self, envs) -> None:
        """Roll out the stochastic policy; relabel; add to the buffer (ODT Algorithm 1, lines 4-5)."""
        state, oc = self.state, self.online
        n = oc.episodes_per_round
        seeds = [oc.exploration_seed + state.round * n + i for i in range(n)]
        targets = np.full(n, self.exploration_return)
        rollouts = run_episodes(self._agent(False, state.generator), self._env_fn(), targets, seeds,
                                self.config.eval.max_episode_steps, record=True, envs=envs)
        if oc.add_rollouts:
            state.buffer.add([relabel(t, self.config.data.discount) for t in rollouts.trajectories])
        state.env_steps += int(rollouts.env_steps)
        state.rollout = {
            "return_mean": float(rollouts.returns.mean()),
            "return_std": float(rollouts.returns.std()),
            "return_max": float(rollouts.returns.max()),
            "length_mean": float(rollouts.lengths.mean()),
        }

    def _evaluate(self) -> EvalResult:
        """Evaluate as ``eval`` says (kind "eval", ``eval/``) and, with ``online.eval_both_actions``,
        with the other action choice too (kind "eval_sampled" or "eval_mean", its own folder)."""
        deterministic = self.config.eval.deterministic
        result = self._evaluate_with(deterministic, "eval")
        if self.online.eval_both_actions:
            self._evaluate_with(not deterministic, f"eval_{ACTION_MODES[not deterministic]}")
        self.trainer.logger.flush()
        plot_return_vs_samples(self.run_dir / "metrics.jsonl", self.run_dir / "return_vs_samples.png", self.setup.env_id)
        plot_rounds(self.run_dir / "metrics.jsonl", self.run_dir / "online_rounds.png", self.setup.env_id)
        return result

    def _evaluate_with(self, deterministic: bool, kind: str) -> EvalResult:
        state, step = self.state, self.trainer.step
        generator = torch.Generator(device=self.device).manual_seed(self.config.eval.seed)  # used by sampled actions
        result = self.setup.evaluate(self._agent(deterministic, generator, self.setup.evaluation_precision()))
        actions = ACTION_MODES[deterministic]
        result.extra.update(round=state.round, step=step, online_env_steps=state.env_steps, actions=actions)
        result.save(self.run_dir / kind / f"round_{state.round:05d}.json")
        self.trainer.logger.log(step, kind, {**result.metrics(), "round": state.round,
                                             "online_env_steps": state.env_steps, "actions": actions})
        return result

    def _log_round(self) -> None:
        """The round's row (kind "online"): its exploration rollouts, the temperature, the policy
        on a fixed-seed batch from the buffer (``policy_*``) and the buffer's returns."""
        state, objective = self.state, self.trainer.objective
        added = state.round * self.online.episodes_per_round if self.online.add_rollouts else 0
        online_held = min(len(state.buffer), added)
        buffer = {f"buffer_return_{k}": v for k, v in state.buffer.return_summary().items()}
        if online_held:
            buffer["buffer_online_return_mean"] = state.buffer.return_summary(online_held)["newest_mean"]
        self.trainer.logger.log(self.trainer.step, "online", {
            "round": state.round,
            "online_env_steps": state.env_steps,
            **state.rollout,
            "exploration_return": self.exploration_return,
            "buffer_trajectories": len(state.buffer),
            "buffer_transitions": state.buffer.num_transitions,
            "buffer_online_trajectories": online_held,
            **buffer,
            "temperature": float(objective.temperature.detach()),
            "target_entropy": objective.target_entropy,
            **{f"policy_{k}": v for k, v in self._policy_stats().items()},
        })

    def _policy_stats(self) -> dict[str, float]:
        rng = np.random.default_rng([self.config.train.seed, self.state.round])
        batch = batch_to_tensors(self.state.buffer.sample(STATS_WINDOWS, rng=rng), self.device)
        generator = torch.Generator(device=self.device).manual_seed(self.state.round)
        return self.trainer.objective.policy_stats(self.trainer.model, batch, generator)

    # -- the loop ------------------------------------------------------------------------------------
    def run(self, stop_after_rounds: int | None) -> FinetuneResult:
        oc, state, trainer = self.online, self.state, self.trainer
        resumed = trainer.resume(state)  # a fresh run: seeds torch and starts the logs
        if not resumed and oc.start_from:
            self._start_from(Path(oc.start_from))
            self._evaluate()
            ckpt.save_model(self.run_dir / "pretrained", trainer.model, self.setup.model_info)
            trainer.save_checkpoint(state)
        if state.phase == "pretrain":
            trainer.progress = self.progress
            trainer.fit(state, steps=oc.pretrain_updates, checkpoint_end=False)
            trainer.progress = False
            self._evaluate()
            ckpt.save_model(self.run_dir / "pretrained", trainer.model, self.setup.model_info)
            state.phase = "online"
            trainer.save_checkpoint(state)
        last_round = oc.rounds if stop_after_rounds is None else min(oc.rounds, stop_after_rounds)
        bar = self._round_bar(last_round)
        envs = make_vector_env(self._env_fn(), oc.episodes_per_round, mode=self.config.eval.vector_env)
        try:
            while state.round < last_round:
                if state.rollout is None:
                    self._collect(envs)
                round_end = oc.pretrain_updates + (state.round + 1) * oc.updates_per_round
                trainer.fit(state, steps=round_end, checkpoint_end=False)
                state.round += 1
                self._log_round()
                state.rollout = None
                if state.round == oc.rounds or (oc.eval_every and state.round % oc.eval_every == 0):
                    self._evaluate()
                if state.round % oc.checkpoint_every == 0 or state.round == last_round:
                    trainer.save_checkpoint(state)
                if bar is not None:
                    bar.update(1)
        finally:
            envs.close()
            if bar is not None:
                bar.close()
        trainer.logger.close()
        ckpt.save_model(self.run_dir / "model", trainer.model, self.setup.model_info)
        return self._result()

    def _start_from(self, folder: Path) -> None:
        oc = self.online
        if not (folder / "trainer.json").exists():
            folder = folder / "checkpoints" / f"step_{oc.pretrain_updates:08d}"
        where = f"online.start_from: {folder}"
        if not (folder / "trainer.json").exists():
            raise ConfigError(f"{where}: no training checkpoint there (pretrain a run with online.rounds=0 first)")
        model, _ = ckpt.load_model(folder)
        tensors, saved = ckpt.load_training_state(folder)
        source = saved.get("source_state", {})
        if saved.get("step") != oc.pretrain_updates or source.get("phase") != "online" or source.get("round") != 0:
            raise ConfigError(f"{where}: not the end of a pretraining of online.pretrain_updates = {oc.pretrain_updates} "
                              f"updates (step {saved.get('step')}, round {source.get('round')})")
        try:
            self.trainer.restore(model, tensors, saved, self.state)
        except (KeyError, ValueError, TypeError, RuntimeError, IndexError) as exc:
            detail = str(exc).splitlines()[0] if str(exc) else ""
            raise ConfigError(f"{where}: does not fit this run, e.g. another model or train.optimizer "
                              f"({exc.__class__.__name__}: {detail})") from None
        for group in self.trainer.objective.temperature_optimizer.param_groups:
            group["lr"] = oc.temperature_lr

    def _round_bar(self, last_round: int):
        if not self.progress:
            return None
        from tqdm import tqdm

        return tqdm(total=last_round, initial=self.state.round, desc="online rounds", unit="round", dynamic_ncols=True)

    def _result(self) -> FinetuneResult:
        evaluations = [load_eval_result(p) for p in sorted((self.run_dir / "eval").glob("round_*.json"))]
        initial = evaluations[0] if evaluations else None
        final = evaluations[-1] if len(evaluations) > 1 else None
        sections = []
        for title, result in (("Before online finetuning", initial), ("After online finetuning", final)):
            if result is not None:
                sections.append(f"## {title}: round {result.extra['round']}, {result.extra['online_env_steps']} online "
                                f"environment steps\n\n{result.table()}\n")
        atomic_write_text(self.run_dir / "eval_table.md", "\n".join(sections))
        plot = self.run_dir / "return_vs_samples.png"
        return FinetuneResult(self.run_dir, evaluations, initial, final, plot if plot.exists() else None)
