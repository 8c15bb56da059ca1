"""The one training loop, shared by offline DT, online ODT and Atari.

What differs between them is pluggable: the batch source (``WindowSampler`` over a dataset, or
ODT's trajectory replay buffer), the objective (``DTObjective`` or ODT's NLL-entropy objective)
and the evaluation callback. ``Trainer.fit`` runs updates, logs, evaluates, checkpoints, and
resumes exactly (model, optimiser, objective state, batch-source RNG and torch RNG restored).
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path
from typing import Any, Callable, Protocol

import numpy as np
import torch

from seqrl.config import ConfigError, TrainConfig
from seqrl.models.precision import autocast, native_bf16, resolve_train_precision
from seqrl.training import checkpoint as ckpt
from seqrl.training.losses import DTObjective, Objective
from seqrl.training.optim import learning_rate_at, make_optimizer, set_learning_rate
from seqrl.training.transfer import CarryOver
from seqrl.utils.logger import RunLogger


class BatchSource(Protocol):
    def sample(self, batch_size: int | None = None) -> dict[str, np.ndarray]: ...
    def get_state(self) -> Any: ...
    def set_state(self, state: Any) -> None: ...


class TrainingDiverged(RuntimeError):
    """The loss or the gradient norm became NaN or inf; nothing after the last checkpoint is saved."""


def resolve_device(name: str = "auto") -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def check_device(name: str, key: str = "train.device") -> None:
    """Refuse a CUDA device this machine does not have (before a run writes anything)."""
    device = resolve_device(name)
    if device.type != "cuda":
        return
    count = torch.cuda.device_count() if torch.cuda.is_available() else 0
    if (device.index or 0) >= count:
        raise ConfigError(f"{key}: '{name}' is not present on this machine ({count} CUDA devices)")


def batch_to_tensors(batch: dict[str, np.ndarray], device: torch.device) -> dict[str, torch.Tensor]:
    out = {}
    for key, value in batch.items():
        t = torch.from_numpy(np.ascontiguousarray(value))
        if key == "timesteps" or (key.split("/")[0] == "actions" and np.issubdtype(value.dtype, np.integer)):
            t = t.long()
        elif key == "mask":
            t = t.bool()
        elif t.dtype != torch.uint8:
            t = t.float()
        out[key] = t.to(device, non_blocking=True)
    return out


def check_context_length(batch: dict[str, np.ndarray], model: torch.nn.Module) -> None:
    """A batch's windows must be the model's K steps long: with no position embedding a model takes
    shorter windows without complaint, and would train on a K it is never evaluated with."""
    model_config = getattr(model, "config", None)
    window = batch["mask"].shape[1]
    if model_config is not None and window != model_config.context_length:
        raise ConfigError(f"the batch source gives windows of K = {window} steps, the model's context length is "
                          f"K = {model_config.context_length} (build the sampler with SamplerConfig.for_model)")


class Trainer:
    def __init__(
        self,
        model: torch.nn.Module,
        config: TrainConfig = TrainConfig(),
        objective: Objective | None = None,
        run_dir: str | Path | None = None,
        model_info: dict[str, Any] | None = None,
        logger: RunLogger | None = None,
        progress: bool = True,
        carry_over: CarryOver | None = None,
    ):
        """``carry_over``: what the model took from another (``seqrl.training.transfer``), whose
        parameters learn at ``train.carried_lr_scale`` times the rate, the body of them frozen for
        the first ``train.freeze_body_steps`` steps."""
        self.config = config
        self.device = resolve_device(config.device)
        if config.num_threads:
            torch.set_num_threads(config.num_threads)
        self.model = model.to(self.device)
        self.precision = resolve_train_precision(config.precision, self.device)
        if self.precision == "bf16" and not native_bf16(self.device):
            warnings.warn(f"train.precision=bf16 on a {self.device.type} without native bf16 (neither AMX nor "
                          f"AVX-512 BF16 on a CPU, compute capability < 8 on CUDA): autocast emulates it, several "
                          f"times slower than fp32; train.precision=auto picks fp32 here", stacklevel=2)
        self.objective = objective or DTObjective(config.state_loss_weight, config.return_loss_weight)
        self.optimizer = make_optimizer(self.model, config, carry_over.carried if carry_over else ())
        body = set(carry_over.body) if carry_over and config.freeze_body_steps else set()
        self._frozen_body = [p for name, p in self.model.named_parameters() if name in body]
        self.run_dir = Path(run_dir) if run_dir is not None else None
        self.model_info = model_info or {}
        self.logger = logger or RunLogger(self.run_dir)
        self.progress = progress
        self.step = 0
        self._first_bad: torch.Tensor | None = None  # (1-based step, loss, grad norm) of the first non-finite update
        self._begun = False  # set once the run has been seeded fresh or restored from a checkpoint
        self._forward_model = torch.compile(self.model) if config.compile else self.model
        self.ema = _averaged(self.model, config.ema_decay)

    @property
    def policy_model(self) -> torch.nn.Module:
        """The weights that act: the moving average where ``train.ema_decay`` is set, else the model."""
        return self.model if self.ema is None else self.ema.module

    # -- one update ---------------------------------------------------------------------------
    def train_step(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        self.model.train()
        self._freeze_body()
        set_learning_rate(self.optimizer, learning_rate_at(self.step, self.config))
        with autocast(self.precision, self.device):
            loss, metrics = self.objective(self._forward_model, batch)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.config.grad_clip)
        self._watch(loss.detach(), grad_norm.detach())
        self.optimizer.step()
        if self.ema is not None:
            self.ema.update_parameters(self.model)
        metrics.update(self.objective.after_step(self._forward_model, batch, None))
        self.step += 1
        metrics["loss"] = loss.detach()
        metrics["grad_norm"] = grad_norm.detach()
        return metrics

    def _freeze_body(self) -> None:
        # a parameter without a gradient is skipped by the optimiser: no step, no weight decay, and
        # no moments until it is unfrozen (its Adam then starts as a fresh parameter's would)
        frozen = self.step < self.config.freeze_body_steps
        for p in self._frozen_body:
            p.requires_grad_(not frozen)

    def _watch(self, loss: torch.Tensor, grad_norm: torch.Tensor) -> None:
        """Remember the first update whose loss or gradient norm is not finite, without a device
        sync; ``check_finite`` reads it where the loop syncs anyway (logs, evaluations, checkpoints)."""
        step = torch.full((), float(self.step + 1), dtype=torch.float64, device=loss.device)  # a fill, not a copy
        values = torch.stack([step, loss.double(), grad_norm.double()])
        if self._first_bad is None:
            self._first_bad = torch.zeros(3, dtype=torch.float64, device=loss.device)
        fresh = (self._first_bad[0] == 0) & ~(torch.isfinite(loss) & torch.isfinite(grad_norm))
        self._first_bad = torch.where(fresh, values, self._first_bad)

    def check_finite(self) -> None:
        """Raise ``TrainingDiverged`` naming the first update that went non-finite, if any did."""
        if self._first_bad is None:
            return
        step, loss, grad_norm = self._first_bad.tolist()
        if step == 0:
            return
        kept = ""
        if self.run_dir is not None and (self.checkpoint_root / "latest.json").exists():
            kept = f"; the last checkpoint, {ckpt.latest_training_checkpoint(self.checkpoint_root)}, is kept"
        raise TrainingDiverged(f"training stopped at step {int(step)}: the loss is {loss:g} and the gradient norm "
                               f"{grad_norm:g}; nothing after the last checkpoint was saved{kept}")

    # -- the loop -------------------------------------------------------------------------------
    def fit(
        self,
        source: BatchSource,
        steps: int | None = None,
        evaluate: Callable[["Trainer"], dict[str, Any]] | None = None,
        resume: bool = False,
        checkpoint_end: bool = True,
    ) -> list[dict[str, Any]]:
        """Train until ``self.step == steps`` (default ``config.steps``); returns the eval results.

        With ``resume`` and a checkpoint in ``run_dir/checkpoints``, training continues from it and
        ends with the same weights and logs an uninterrupted run would have produced.
        ``checkpoint_end=False`` skips the checkpoint at ``steps`` (periodic ones are still written):
        for callers such as ODT's online rounds that save their own once the round is complete.
        """
        cfg = self.config
        total = steps if steps is not None else cfg.steps
        if resume:
            self.resume(source)
        elif self.step == 0 and not self._begun:
            # a fresh run; later calls (ODT's online rounds) continue the same RNG stream
            torch.manual_seed(cfg.seed)
            self.logger.truncate_after(-1)
            self._begun = True
        results: list[dict[str, Any]] = []
        bar = self._progress_bar(total)
        window_start, window_steps = time.perf_counter(), 0
        while self.step < total:
            batch = source.sample(cfg.batch_size)
            check_context_length(batch, self.model)
            batch = batch_to_tensors(batch, self.device)
            metrics = self.train_step(batch)
            window_steps += 1
            at_end = self.step == total
            due_log = self.step % cfg.log_every == 0 or at_end
            due_eval = evaluate is not None and self._eval_due(total)
            if due_log or due_eval:
                self.check_finite()  # (checkpoints check it themselves)
            if due_log:
                elapsed = time.perf_counter() - window_start
                row = {k: float(v) for k, v in metrics.items()}
                row["learning_rate"] = learning_rate_at(self.step - 1, cfg)  # the base rate (carried-over groups scale it)
                row["steps_per_s"] = window_steps / max(elapsed, 1e-9)
                self.logger.log(self.step, "train", row)
                if bar is not None:
                    bar.set_postfix(loss=f"{row['loss']:.4f}", steps_s=f"{row['steps_per_s']:.1f}")
                window_start, window_steps = time.perf_counter(), 0
            if bar is not None:
                bar.update(1)
            if due_eval:
                paused = time.perf_counter()
                results.append(evaluate(self))
                window_start += time.perf_counter() - paused  # steps_per_s counts training time only
                if bar is not None:
                    bar.unpause()  # and so does the bar's rate
            periodic = not at_end and self.step % cfg.checkpoint_every == 0
            if self.run_dir is not None and (periodic or (at_end and checkpoint_end)):
                self.save_checkpoint(source)
        if bar is not None:
            bar.close()
        self.logger.flush()
        return results

    def _eval_due(self, total: int) -> bool:
        """Every ``eval_every`` steps, and at the last step unless ``eval_at_end`` is false."""
        periodic = self.config.eval_every and self.step % self.config.eval_every == 0
        return bool(periodic or (self.step == total and self.config.eval_at_end))

    def _progress_bar(self, total: int):
        if not self.progress:
            return None
        from tqdm import tqdm

        return tqdm(total=total, initial=self.step, desc="train", unit="step", dynamic_ncols=True, mininterval=1.0)

    # -- checkpoints ----------------------------------------------------------------------------
    @property
    def checkpoint_root(self) -> Path:
        assert self.run_dir is not None
        return self.run_dir / "checkpoints"

    def save_checkpoint(self, source: BatchSource) -> Path:
        self.check_finite()
        tensors, optim_plain = ckpt.optimizer_to_tensors(self.optimizer)
        tensors["rng.torch"] = torch.get_rng_state()
        if torch.cuda.is_available():
            tensors["rng.cuda"] = torch.cuda.get_rng_state()
        objective_state = self.objective.state_dict()
        for key, value in objective_state.get("tensors", {}).items():
            tensors[f"objective.{key}"] = value
        if self.ema is not None:  # the model files hold the average (what evaluates), these the weights trained
            tensors.update({f"weights.{k}": v for k, v in self.model.state_dict().items()})
            tensors["ema.n_averaged"] = self.ema.n_averaged
        source_state, source_arrays = _split_arrays(source.get_state(), "source")
        tensors.update({k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in source_arrays.items()})
        state = {
            "optimizer": optim_plain,
            "source_state": source_state,
            "objective": objective_state.get("plain", {}),
        }
        return ckpt.save_training_checkpoint(self.checkpoint_root, self.step, self.policy_model, self.model_info, tensors, state,
                                             keep=self.config.keep_checkpoints)

    def resume(self, source: BatchSource) -> bool:
        """Restore the latest checkpoint under run_dir, if any; returns whether one was found."""
        if self.run_dir is None:
            return False
        self._begun = True
        folder = ckpt.latest_training_checkpoint(self.checkpoint_root)
        if folder is None:
            torch.manual_seed(self.config.seed)
            self.logger.truncate_after(-1)
            return False
        model, _ = ckpt.load_model(folder)
        tensors, state = ckpt.load_training_state(folder)
        try:
            self._restore(model, tensors, state, source)
        except (KeyError, ValueError, TypeError, RuntimeError, IndexError) as exc:
            # a checkpoint that does not fit this run (tampered, or from another config)
            detail = str(exc).splitlines()[0] if str(exc) else ""
            raise ckpt.CheckpointError(
                f"{folder}: does not fit this run ({exc.__class__.__name__}: {detail})"
            ) from None
        self.logger.truncate_after(self.step)
        return True

    def restore(self, model: torch.nn.Module, tensors: dict[str, torch.Tensor], state: dict[str, Any],
                source: BatchSource) -> None:
        """Take over a checkpoint's weights, optimiser, RNG, batch-source and objective state and
        step (what ``resume`` does with the latest one), e.g. another run's."""
        self._begun = True
        self._restore(model, tensors, state, source)

    def _restore(self, model: torch.nn.Module, tensors: dict[str, torch.Tensor], state: dict[str, Any],
                 source: BatchSource) -> None:
        if self.ema is None:
            self.model.load_state_dict(model.state_dict())
        else:
            self.model.load_state_dict({k[len("weights."):]: v for k, v in tensors.items() if k.startswith("weights.")})
            self.ema.module.load_state_dict(model.state_dict())
            self.ema.n_averaged.copy_(tensors["ema.n_averaged"])
        ckpt.optimizer_from_tensors(self.optimizer, tensors, state["optimizer"])
        torch.set_rng_state(tensors["rng.torch"])
        if "rng.cuda" in tensors and torch.cuda.is_available():
            torch.cuda.set_rng_state(tensors["rng.cuda"])
        source.set_state(_join_arrays(state["source_state"], tensors))
        objective_tensors = {k[len("objective."):]: v for k, v in tensors.items() if k.startswith("objective.")}
        self.objective.load_state_dict({"tensors": objective_tensors, "plain": state.get("objective", {})})
        self.step = int(state["step"])


def _averaged(model: torch.nn.Module, decay: float | None):
    """torch's ``AveragedModel`` of ``model`` as an exponential moving average (parameters and
    buffers), or None without a decay."""
    if decay is None:
        return None
    from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

    return AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(decay), use_buffers=True)


# ----------------------------------------------------------------------------------------------
# Batch-source states holding arrays (ODT's replay buffer): the arrays go to safetensors, the
# rest to JSON, with {"__array__": key} left in place of each array


def _split_arrays(state: Any, prefix: str) -> tuple[Any, dict[str, np.ndarray]]:
    arrays: dict[str, np.ndarray] = {}

    def walk(value: Any, path: str) -> Any:
        if isinstance(value, np.ndarray):
            arrays[path] = value
            return {"__array__": path}
        if isinstance(value, dict):
            return {k: walk(v, f"{path}.{k}") for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [walk(v, f"{path}.{i}") for i, v in enumerate(value)]
        return value

    return walk(state, prefix), arrays


def _join_arrays(state: Any, tensors: dict[str, torch.Tensor]) -> Any:
    if isinstance(state, dict):
        if set(state) == {"__array__"}:
            return tensors[state["__array__"]].numpy()
        return {k: _join_arrays(v, tensors) for k, v in state.items()}
    if isinstance(state, list):
        return [_join_arrays(v, tensors) for v in state]
    return state
