"""Experiment configuration: one frozen dataclass per component, composed in ExperimentConfig.

YAML files and ``section.key=value`` overrides are parsed into these dataclasses with type
checks; an unknown key or a wrong type is a ``ConfigError`` naming the file and the key.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from seqrl.data.sampling import WINDOWS, SamplerConfig
from seqrl.envs import MAX_SEED, VECTOR_ENV_MODES
from seqrl import evaluation
from seqrl.evaluation import EVAL_PRECISIONS
from seqrl.models.config import DTConfig
from seqrl.utils.io import json_ready
from seqrl.utils.names import did_you_mean


class ConfigError(ValueError):
    pass


def unknown_key_error(where: str, key: str, known: typing.Iterable[str], prefix: str = "") -> ConfigError:
    """``prefix + key`` is not a key here: the error lists the ``known`` ones and, when one is
    close enough to be what was meant (a typo, or a short name such as ``lr``), names it."""
    known = list(known)
    guess = did_you_mean(key, known, prefix)
    return ConfigError(f"{where}: unknown key '{prefix}{key}' (known: {', '.join(known)}){guess}")


def config_keys(config: Any) -> list[str]:
    """Every ``section.key`` of a config (``ExperimentConfig()`` or a subclass's instance)."""
    sections = [(f.name, getattr(config, f.name)) for f in dataclasses.fields(config)]
    return [f"{name}.{f.name}" for name, section in sections if dataclasses.is_dataclass(section)
            for f in dataclasses.fields(section)]


def check_finite_fields(section: Any, name: str) -> None:
    """NaN and inf pass checks such as ``x <= 0``: refuse them in every float field first."""
    for f in dataclasses.fields(section):
        value = getattr(section, f.name)
        values = value if isinstance(value, tuple) else (value,)
        if any(isinstance(v, float) and not math.isfinite(v) for v in values):
            raise ConfigError(f"{name}.{f.name} must be finite, got {value}")


@dataclass(frozen=True)
class DataConfig:
    dataset: str = "hopper-medium-v5"  # D4RL HDF5 path, Minari folder, or Minari id
    return_scale: float | None = None  # None: the environment's default (1000 for MuJoCo)
    discount: float = SamplerConfig.discount  # returns-to-go discount (the DT uses undiscounted returns)
    # timesteps are clipped to timestep_limit - 1 (and the model's timestep table holds them)
    timestep_limit: int = SamplerConfig.timestep_limit
    top_fraction: float = 1.0  # keep only the best fraction of episodes by return (%BC); 1.0 keeps all
    # keep this fraction of the dataset's episodes, drawn at random, the same ones in every run (less
    # data, as a transfer study's small target set); 1.0 keeps all
    episode_fraction: float = 1.0
    # "start": a training window starts at a uniformly drawn step (the DT code's); "end": it ends there,
    # which trains an episode's first actions K times as often (seqrl.data.sampling)
    window_sampling: str = SamplerConfig.window_sampling
    # several datasets, of different environments, for one model (seqrl.multi_env): its body shared,
    # each environment's state and action layers its own; set, they replace `dataset`
    datasets: tuple[str, ...] = ()
    mix: tuple[float, ...] = ()  # each of `datasets`' share of a batch, in order; empty: equal shares

    def __post_init__(self):
        check_finite_fields(self, "data")
        self._check_datasets()
        if not 0.0 < self.discount <= 1.0:
            raise ConfigError(f"data.discount must be in (0, 1], got {self.discount}")
        if self.return_scale is not None and self.return_scale <= 0:
            raise ConfigError(f"data.return_scale must be > 0, got {self.return_scale}")
        if not 0.0 < self.top_fraction <= 1.0:
            raise ConfigError(f"data.top_fraction must be in (0, 1], got {self.top_fraction}")
        if not 0.0 < self.episode_fraction <= 1.0:
            raise ConfigError(f"data.episode_fraction must be in (0, 1], got {self.episode_fraction}")
        if self.timestep_limit < 1:
            raise ConfigError(f"data.timestep_limit must be >= 1, got {self.timestep_limit}")
        if self.window_sampling not in WINDOWS:
            raise ConfigError(f"data.window_sampling must be one of {', '.join(WINDOWS)}, got {self.window_sampling!r}")

    def _check_datasets(self) -> None:
        if len(self.datasets) == 1:
            raise ConfigError(f"data.datasets needs two or more datasets, got one ({self.datasets[0]}): "
                              f"set data.dataset for a run on one")
        if len(set(self.datasets)) < len(self.datasets):
            raise ConfigError(f"data.datasets names a dataset twice: {list(self.datasets)}")
        if self.mix and len(self.mix) != len(self.datasets):
            raise ConfigError(f"data.mix has {len(self.mix)} shares for the {len(self.datasets)} datasets of data.datasets")
        if any(share <= 0 for share in self.mix):
            raise ConfigError(f"data.mix: every share must be > 0, got {list(self.mix)}")


OPTIMIZERS = ("adamw", "lamb")
TRAIN_PRECISIONS = ("fp32", "bf16", "auto")


@dataclass(frozen=True)
class TrainConfig:
    steps: int = 100_000
    batch_size: int = 64
    learning_rate: float = 1e-4
    weight_decay: float = 1e-4
    betas: tuple[float, float] = (0.9, 0.999)
    warmup_steps: int = 10_000  # linear warm-up, then the schedule below
    lr_schedule: str = "constant"  # "constant" (DT gym) or "cosine" (DT Atari)
    optimizer: str = "adamw"  # "adamw" (DT code) or "lamb" (ODT code; seqrl.training.lamb)
    grad_clip: float = 0.25
    # an exponential moving average of the weights (each step: ema = d * ema + (1 - d) * weights),
    # which evaluations and the saved model use; None: the weights themselves (the DT code's)
    ema_decay: float | None = None
    state_loss_weight: float = 0.0
    return_loss_weight: float = 0.0
    log_every: int = 100
    checkpoint_every: int = 10_000
    # how many of the newest training checkpoints stay in checkpoints/; 0 keeps every one (to
    # evaluate an earlier step again: seqrl eval RUN/checkpoints/step_XXXXXXXX)
    keep_checkpoints: int = 1
    eval_every: int = 0  # evaluate every this many steps; 0: only at the end (see eval_at_end)
    eval_at_end: bool = True  # evaluate after the last step (false: no final evaluation, unless eval_every hits it)
    seed: int = 0
    device: str = "auto"  # "auto" picks CUDA when present
    # "fp32", "bf16" (autocast, fp32 master weights) or "auto": bf16 where the device computes it
    # natively (CUDA compute capability 8+, a CPU with AMX or AVX-512 BF16), else fp32; a run's
    # config.yaml records the one it trained in
    precision: str = "fp32"
    compile: bool = False  # torch.compile the model
    num_threads: int | None = None  # torch intra-op threads; None leaves torch's default
    # a run folder, model folder or checkpoints/step_* folder whose weights this run starts from
    # (seqrl train --init-from; seqrl.training.transfer): all of them where the observation and
    # action sizes agree, else the transformer body with fresh state and action layers; None: a fresh model
    init_from: str | None = None
    freeze_body_steps: int = 0  # the carried-over body takes no update in the first this many steps
    carried_lr_scale: float = 1.0  # the carried-over parameters learn at this times the learning rate

    def __post_init__(self):
        check_finite_fields(self, "train")
        for key in ("steps", "batch_size", "log_every", "checkpoint_every"):
            if getattr(self, key) < 1:
                raise ConfigError(f"train.{key} must be >= 1, got {getattr(self, key)}")
        if self.warmup_steps < 0 or self.eval_every < 0 or self.keep_checkpoints < 0:
            raise ConfigError("train.warmup_steps, train.eval_every and train.keep_checkpoints must be >= 0")
        if self.learning_rate <= 0:
            raise ConfigError(f"train.learning_rate must be > 0, got {self.learning_rate}")
        if self.weight_decay < 0:
            raise ConfigError(f"train.weight_decay must be >= 0, got {self.weight_decay}")
        if not all(0.0 <= b < 1.0 for b in self.betas):
            raise ConfigError(f"train.betas must be in [0, 1), got {list(self.betas)}")
        if self.grad_clip <= 0:
            raise ConfigError(f"train.grad_clip must be > 0, got {self.grad_clip}")
        if self.ema_decay is not None and not 0.0 < self.ema_decay < 1.0:
            raise ConfigError(f"train.ema_decay must be in (0, 1) (or null: no average), got {self.ema_decay}")
        check_seed("train.seed", self.seed)
        for key in ("state_loss_weight", "return_loss_weight"):
            if getattr(self, key) < 0:
                raise ConfigError(f"train.{key} must be >= 0, got {getattr(self, key)}")
        if self.num_threads is not None and self.num_threads < 1:
            raise ConfigError(f"train.num_threads must be >= 1 (or null for torch's default), got {self.num_threads}")
        self._check_init_from()
        if self.device != "auto":
            import torch

            try:
                torch.device(self.device)
            except RuntimeError:
                raise ConfigError(f"train.device must be 'auto', 'cpu', 'cuda' or 'cuda:N', got '{self.device}'") from None
        if self.lr_schedule not in ("constant", "cosine"):
            raise ConfigError(f"train.lr_schedule must be 'constant' or 'cosine', got '{self.lr_schedule}'")
        if self.optimizer not in OPTIMIZERS:
            raise ConfigError(f"train.optimizer must be one of {', '.join(OPTIMIZERS)}, got '{self.optimizer}'")
        if self.precision not in TRAIN_PRECISIONS:
            raise ConfigError(f"train.precision must be one of {', '.join(TRAIN_PRECISIONS)}, got '{self.precision}'")

    def _check_init_from(self) -> None:
        if self.init_from == "":
            raise ConfigError("train.init_from must name a run or model folder (or be null), got ''")
        if self.freeze_body_steps < 0:
            raise ConfigError(f"train.freeze_body_steps must be >= 0, got {self.freeze_body_steps}")
        if self.carried_lr_scale <= 0:
            raise ConfigError(f"train.carried_lr_scale must be > 0, got {self.carried_lr_scale}")


@dataclass(frozen=True)
class EvalConfig:
    env_id: str | None = None  # None: the dataset's environment
    episodes: int = evaluation.EPISODES  # per target return (the papers use 100)
    # per target return at the train.eval_every evaluations before the last step (a learning curve
    # for less than the final evaluation's cost); None: as many as `episodes`
    interim_episodes: int | None = None
    target_returns: tuple[float, ...] | None = None  # None: the environment's defaults (DT paper)
    max_episode_steps: int = evaluation.MAX_EPISODE_STEPS  # an evaluation episode ends after this many steps
    seed: int = evaluation.SEED  # episode i of an evaluation resets with seed + i
    # "sync", "async" (a process per copy), "pipelined" (seqrl.evaluation.rollout: env workers step
    # half the episodes while the model acts for the other half) or "auto": sync, measured the
    # fastest on the real workload (BENCHMARKS.md, eval-real; a fixed rule, never the load)
    vector_env: str = evaluation.VECTOR_ENV
    slots: int | None = None  # episodes in flight (a new one starts as one ends); None: every episode at once
    # inference "fp32", "bf16" (autocast) or "auto": on hardware with native bf16 (CUDA compute
    # capability 8+, a CPU with AMX or AVX-512 bf16), bf16 for a bf16-trained model and where it was
    # validated (vector observations, benchmarks' bf16-quality); else fp32
    precision: str = "auto"
    deterministic: bool = True  # use the mean action of a stochastic policy
    context_length: int | None = None  # timesteps an action is conditioned on; None: the model's K (ODT code: 5)

    def __post_init__(self):
        check_finite_fields(self, "eval")
        if self.episodes < 1:
            raise ConfigError(f"eval.episodes must be >= 1, got {self.episodes}")
        if self.interim_episodes is not None and self.interim_episodes < 1:
            raise ConfigError(f"eval.interim_episodes must be >= 1 or null, got {self.interim_episodes}")
        if self.max_episode_steps < 1:
            raise ConfigError(f"eval.max_episode_steps must be >= 1, got {self.max_episode_steps}")
        if self.context_length is not None and self.context_length < 1:
            raise ConfigError(f"eval.context_length must be >= 1 (or null for the model's K), got {self.context_length}")
        if self.vector_env not in VECTOR_ENV_MODES:
            raise ConfigError(f"eval.vector_env must be one of {', '.join(VECTOR_ENV_MODES)}, got '{self.vector_env}'")
        if self.slots is not None and self.slots < 1:
            raise ConfigError(f"eval.slots must be >= 1 or null, got {self.slots}")
        if self.precision not in EVAL_PRECISIONS:
            raise ConfigError(f"eval.precision must be one of {', '.join(EVAL_PRECISIONS)}, got '{self.precision}'")
        check_seed("eval.seed", self.seed)


def check_seed(key: str, seed: int) -> None:
    if not 0 <= seed <= MAX_SEED:
        raise ConfigError(f"{key} must be in [0, {MAX_SEED}], got {seed}")


@dataclass(frozen=True)
class ExperimentConfig:
    name: str = "dt"
    output_dir: str = "runs"
    data: DataConfig = field(default_factory=DataConfig)
    model: DTConfig = field(default_factory=DTConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)

    def __post_init__(self):
        # a loss weight for a head the model does not have would fail at the first update
        for head, weight in (("state", self.train.state_loss_weight), ("return", self.train.return_loss_weight)):
            if weight and not getattr(self.model, f"predict_{head}"):
                raise ConfigError(f"train.{head}_loss_weight is {weight}, but the model has no {head} head "
                                  f"(set model.predict_{head}=true, or the weight to 0)")

    def to_dict(self) -> dict[str, Any]:
        return json_ready(dataclasses.asdict(self))

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)


# ----------------------------------------------------------------------------------------------
# Parsing


# how a run computes and how often it saves its state, not what it is: a finished run that differs
# from a plan only in these ran that plan, and a run resumes with other values (another machine:
# its device, its cores, whether its CPU computes bf16 natively; bf16 training keeps the evaluation
# return, BENCHMARKS.md's bf16-quality; a checkpoint, kept or not, changes nothing the run computes,
# tests/reliability/test_kill_resume.py)
EXECUTION_KEYS = ("train.device", "train.num_threads", "train.precision", "train.compile", "train.checkpoint_every",
                  "train.keep_checkpoints")


def without_execution_keys(data: dict[str, Any]) -> dict[str, Any]:
    """A whole config mapping less ``EXECUTION_KEYS``: what two runs must share to be one run."""
    out = dict(data)
    for dotted in EXECUTION_KEYS:
        section, key = dotted.split(".")
        if isinstance(out.get(section), dict):
            out[section] = {k: v for k, v in out[section].items() if k != key}
    return out


# settings that were renamed, old dotted key -> new: a config that still uses an old name loads,
# with a one-line warning (each source is upgraded before sources are merged)
RENAMED_KEYS = {
    "data.max_episode_len": "data.timestep_limit",
    "model.max_episode_len": "model.timestep_table_size",
    "eval.max_episode_len": "eval.max_episode_steps",
}


# settings added after runs had been written without them, dotted key -> the value with which
# every such run ran (the behaviour before the setting existed): a finished run that does not name
# one of these still ran the config that names it at this value. Other unnamed settings are not
# assumed, since a new setting may change what runs.
ADDED_KEYS = {
    "model.timestep_embedding": True,
    "eval.interim_episodes": None,
    "data.window_sampling": "start",
    "train.ema_decay": None,
    "train.init_from": None,
    "train.freeze_body_steps": 0,
    "train.carried_lr_scale": 1.0,
    "data.datasets": (),
    "data.episode_fraction": 1.0,
    "data.mix": (),
}


def fill_added_keys(data: dict[str, Any]) -> dict[str, Any]:
    """A whole config mapping ``data`` with each of ``ADDED_KEYS`` it lacks at its earlier value."""
    for dotted, value in ADDED_KEYS.items():
        section, key = dotted.split(".")
        if isinstance(data.get(section), dict) and key not in data[section]:
            data = {**data, section: {**data[section], key: value}}
    return data


def upgrade_keys(data: Any, where: str = "config", prefix: str = "", warn: bool = True) -> Any:
    """``data`` (a config mapping, or its section ``prefix`` such as ``"eval."``) with every
    renamed key under its new name; giving both names of one setting is an error."""
    if not isinstance(data, dict):
        return data
    for old, new in RENAMED_KEYS.items():
        section, old_key = old.split(".")
        new_key = new.split(".")[1]
        if prefix == "" and isinstance(data.get(section), dict) and old_key in data[section]:
            data = {**data, section: _rename_key(data[section], old_key, new_key, where, old, new, warn)}
        elif prefix == f"{section}." and old_key in data:
            data = _rename_key(data, old_key, new_key, where, old, new, warn)
    return data


def _rename_key(node: dict[str, Any], old_key: str, new_key: str, where: str, old: str, new: str,
                warn: bool) -> dict[str, Any]:
    if new_key in node:
        raise ConfigError(f"{where}: '{old}' is the old name of '{new}': give '{new}' only")
    if warn:
        print(f"seqrl: warning: {where}: '{old}' is deprecated, it is now '{new}'", file=sys.stderr)
    return {(new_key if key == old_key else key): value for key, value in node.items()}


def from_dict(cls, data: dict[str, Any], where: str = "config", prefix: str = "", warn_renamed: bool = True):
    """Build dataclass ``cls`` from a nested dict, checking keys and types (``warn_renamed``:
    warn about old key names; False for files seqrl wrote itself, such as checkpoints)."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: '{prefix or cls.__name__}' must be a mapping, got {type(data).__name__}")
    data = upgrade_keys(data, where, prefix, warn_renamed)
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = [k for k in data if k not in fields]
    if unknown:
        raise unknown_key_error(where, unknown[0], sorted(fields), prefix)
    kwargs = {}
    for name, value in data.items():
        key = f"{prefix}{name}"
        hint = hints[name]
        if dataclasses.is_dataclass(hint):
            kwargs[name] = from_dict(hint, value or {}, where, f"{key}.", warn_renamed)
        else:
            kwargs[name] = _coerce(value, hint, where, key)
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{where}: {prefix.rstrip('.') or cls.__name__}: {exc}") from None


def _coerce(value: Any, hint: Any, where: str, key: str) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(value, arg, where, key)
            except ConfigError as exc:
                errors.append(exc)
        raise errors[0]
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            value = [value]
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], where, key) for v in value)
        if len(value) != len(args):
            raise ConfigError(f"{where}: '{key}' needs {len(args)} values, got {len(value)}")
        return tuple(_coerce(v, a, where, key) for v, a in zip(value, args))
    if hint is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{where}: '{key}' must be true or false, got {value!r}")
    if hint is int:
        if (isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value)
                or int(value) != value):
            raise ConfigError(f"{where}: '{key}' must be an integer, got {value!r}")
        return int(value)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: '{key}' must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{where}: '{key}' must be a finite number, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: '{key}' must be a string, got {value!r}")
        return value
    return value


def parse_overrides(overrides: list[str]) -> dict[str, Any]:
    """``["train.steps=10", "model.n_layer=4"]`` -> nested dict; values are read as YAML."""
    nested: dict[str, Any] = {}
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override '{item}' must look like section.key=value")
        key, raw = item.split("=", 1)
        try:
            value = yaml.safe_load(raw) if raw != "" else ""
        except yaml.YAMLError:
            value = raw
        node = nested
        parts = key.strip().split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override '{item}': '{part}' is not a section")
        node[parts[-1]] = value
    return upgrade_keys(nested, "override")


def deep_merge(base: dict[str, Any], update: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = value
    return out


CONFIGS_DIR = Path(__file__).resolve().parent / "configs"


# shipped configs that were renamed, old name -> new: the old name still loads, with a one-line note
RENAMED_CONFIGS = {
    "odt/report002": "odt/dt-architecture",
    **{f"odt/{task}-medium-report002": f"odt/{task}-medium-dt-architecture" for task in ("hopper", "walker2d", "halfcheetah")},
}


def resolve_config(spec: str | Path) -> Path:
    """A YAML file's path, or the name of a config shipped in the package: ``dt/hopper-medium``
    (also with ``.yaml``, or as the checkout's old ``configs/dt/hopper-medium.yaml``; an old name
    of ``RENAMED_CONFIGS`` as its new one)."""
    path = Path(spec)
    if path.exists() or path.is_absolute():
        return path
    name = path.as_posix().removeprefix("configs/")
    if (new := RENAMED_CONFIGS.get(name.removesuffix(".yaml"))) is not None:
        print(f"seqrl: note: the config '{name.removesuffix('.yaml')}' is now named '{new}'", file=sys.stderr)
        name = new
    shipped = CONFIGS_DIR / (name if name.endswith((".yaml", ".yml")) else f"{name}.yaml")
    return shipped if shipped.is_file() else path


def shipped_configs() -> list[tuple[str, str]]:
    """(name, first comment line) of every config shipped in the package, sorted by name."""
    out = []
    for path in CONFIGS_DIR.rglob("*.yaml"):
        first = path.read_text().splitlines()[:1]
        about = first[0].lstrip("#").strip() if first and first[0].startswith("#") else ""
        out.append((path.relative_to(CONFIGS_DIR).with_suffix("").as_posix(), about))
    return sorted(out)


def read_yaml_mapping(path: str | Path, kind: str = "config file") -> dict[str, Any]:
    """A YAML file whose top level is a mapping; every problem is a ConfigError naming the file."""
    path = Path(path)
    if not path.exists():
        shipped = ""
        if not (path.is_absolute() or path.suffix):
            names = [name for name, _ in shipped_configs()]
            guess = did_you_mean(path.as_posix().removeprefix("configs/"), names)
            shipped = f", nor a shipped config's name (seqrl configs lists them){guess}"
        raise ConfigError(f"{path}: no such {kind}{shipped}")
    if not path.is_file():
        raise ConfigError(f"{path}: is a folder, not a {kind}")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not a text file (expected a YAML {kind})") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level must be a mapping")
    return data


def load_yaml(path: str | Path, _chain: tuple[Path, ...] = ()) -> dict[str, Any]:
    path = Path(path)
    if path.resolve() in _chain:
        chain = " -> ".join(p.name for p in (*_chain, path))
        raise ConfigError(f"{path}: 'base:' chain comes back to this file ({chain})")
    data = upgrade_keys(read_yaml_mapping(path), str(path))
    # `base: other.yaml` composes configs (paths relative to this file)
    if "base" in data:
        base_name = data.pop("base")
        if not isinstance(base_name, str):
            raise ConfigError(f"{path}: 'base' must be a file name, got {base_name!r}")
        base = load_yaml(path.parent / base_name, (*_chain, path.resolve()))
        data = deep_merge(base, data)
    return data


def load_config(path: str | Path | None = None, overrides: list[str] | None = None, cls=ExperimentConfig):
    """``path``: a YAML file or a shipped config's name (``dt/hopper-medium``); then the overrides."""
    return from_dict(cls, *config_data(path, overrides))


def config_data(path: str | Path | None, overrides: list[str] | None) -> tuple[dict[str, Any], str]:
    """The settings of a YAML file or shipped config's name with the overrides merged in, and
    where they come from (for error messages)."""
    path = resolve_config(path) if path else None
    data = load_yaml(path) if path else {}
    where = str(path) if path else "config"
    if overrides:
        data = deep_merge(data, parse_overrides(overrides))
        where = f"{where} (with overrides)"
    return data, where


# ----------------------------------------------------------------------------------------------
# Online finetuning (seqrl finetune): the online section and its experiment config


@dataclass(frozen=True)
class OnlineConfig:
    """The ``online`` section. The run's length is ``pretrain_updates + rounds * updates_per_round``
    updates (``train.steps`` is replaced by it); evaluation targets are ``eval.target_returns``."""

    init_from: str | None = None  # a model folder (or run folder) to start from, whose architecture
    # replaces the model section; None: a fresh model as the model section says
    pretrain_updates: int = 0  # offline updates with the ODT objective first (ODT code: 5000)
    rounds: int = 1500  # ODT code: 1500
    updates_per_round: int = 300  # ODT code: 300
    episodes_per_round: int = 1  # rollouts per round, batched in one vector env (ODT code: 1)
    exploration_return: float | None = None  # g_online; None: twice the largest evaluation target
    eval_every: int = 10  # rounds (ODT code: 10); 0: before the first round and after the last only
    buffer_size: int = 1000  # trajectories (ODT code: 1000)
    init_temperature: float = 0.1  # ODT code: 0.1
    target_entropy: float | None = None  # beta; None: -dim(A) as in ODT, 0.5 log|A| for discrete actions
    temperature_lr: float = 1e-4  # the temperature's own Adam (ODT code: 1e-4)
    entropy_samples: int = 1  # Monte-Carlo samples of the squashed Gaussian's entropy (a categorical's is exact)
    exploration_seed: int = 2_000_000  # online episode j resets with exploration_seed + j
    eval_both_actions: bool = True  # also evaluate with the other action choice (mean <-> sampled)
    start_from: str | None = None  # the end-of-pretraining checkpoint of another run to continue (see finetune)
    add_rollouts: bool = True  # false: rollouts are logged but not added to the buffer (a control arm)
    checkpoint_every: int = 10  # rounds; the last round and a stop always checkpoint

    def __post_init__(self):
        check_finite_fields(self, "online")
        check_seed("online.exploration_seed", self.exploration_seed)
        for key in ("pretrain_updates", "rounds", "eval_every"):
            if getattr(self, key) < 0:
                raise ConfigError(f"online.{key} must be >= 0, got {getattr(self, key)}")
        for key in ("updates_per_round", "episodes_per_round", "buffer_size", "entropy_samples", "checkpoint_every"):
            if getattr(self, key) < 1:
                raise ConfigError(f"online.{key} must be >= 1, got {getattr(self, key)}")
        if self.init_temperature <= 0 or self.temperature_lr <= 0:
            raise ConfigError("online.init_temperature and online.temperature_lr must be > 0")


STOCHASTIC_HEADS = ("tanh_gaussian", "categorical")


@dataclass(frozen=True)
class FinetuneConfig(ExperimentConfig):
    """An offline experiment config plus the ``online`` section."""

    name: str = "odt"
    model: DTConfig = field(default_factory=lambda: DTConfig(action_head="tanh_gaussian"))
    online: OnlineConfig = field(default_factory=OnlineConfig)

    def __post_init__(self):
        super().__post_init__()
        if self.online.init_from is None and self.model.action_head not in STOCHASTIC_HEADS:
            raise ConfigError(f"model.action_head must be 'tanh_gaussian' or 'categorical' (discrete actions) for online "
                              f"finetuning, got '{self.model.action_head}'")
        if self.train.init_from is not None:
            raise ConfigError("train.init_from is seqrl train's; seqrl finetune starts from online.init_from (--from)")
        if self.train.ema_decay is not None:  # exploration and the buffer would follow other weights than evaluation
            raise ConfigError("train.ema_decay: a moving average of the weights is for offline training only (seqrl train)")


def load_finetune_config(path: str | Path | None = None, overrides: list[str] | None = None,
                         init_from: str | Path | None = None) -> FinetuneConfig:
    """Like ``seqrl.config.load_config``, plus ``init_from``: when it is given and the config names
    no dataset, the dataset is the one the checkpoint was trained on."""
    data, where = config_data(path, overrides)
    if init_from is not None:
        data = deep_merge(data, {"online": {"init_from": str(init_from)}})
    if isinstance(data.get("model"), dict):
        # a model section replaces FinetuneConfig's default model, whose head is ODT's
        data["model"] = {"action_head": "tanh_gaussian", **data["model"]}
    online = data.get("online")
    source = online.get("init_from") if isinstance(online, dict) else None
    if source and "dataset" not in (data.get("data") or {}):
        dataset = model_meta(source).get("dataset")
        if dataset:
            data = deep_merge(data, {"data": {"dataset": dataset}})
    return from_dict(FinetuneConfig, data, where)


def model_folder(path: str | Path) -> Path:
    """The model folder a path names: a run folder's ``model/`` or the folder itself."""
    path = Path(path)
    return path / "model" if (path / "model" / "model.json").exists() else path


def model_meta(path: str | Path) -> dict[str, Any]:
    """The ``model.json`` of the model folder ``path`` names (a ConfigError names it when it is missing or broken)."""
    meta_path = model_folder(path) / "model.json"
    if not meta_path.exists():
        raise ConfigError(f"{meta_path}: missing (online.init_from needs a seqrl model folder)")
    try:
        return json.loads(meta_path.read_text())
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{meta_path}: not valid JSON ({exc})") from None
