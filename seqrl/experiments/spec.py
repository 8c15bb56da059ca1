"""Sweep specs: one YAML file describes a study, expanded here into validated runs.

A spec names a base config, the settings to compare, the seeds and the evaluation schedule::

    name: hidden_size
    kind: dt                                # dt (seqrl.offline.train) or odt (seqrl.online.finetune)
    base: dt/halfcheetah-medium             # a shipped config's name, a config file (relative to the spec) or a mapping
    overrides: {train.steps: 100000}        # for every run; also a list of "section.key=value"
    grid:                                   # every combination of these values ...
      model.embed_dim: [32, 64, 128, 256, 512]
    settings:                               # ... times each of these (optional)
      - {name: hopper, data.dataset: hopper-medium-v5, eval.target_returns: [3600, 1800]}
    seeds: [0, 1, 2]                        # or a count: 3 means 0, 1, 2
    evaluation: {every: 10000, target_returns: [12000, 6000], episodes: 100}
    resources: {cpus: 1, gpus: 0}           # per run, for --backend ray
    budget: "15 runs x 100k steps"          # free text, for the reader
    also_evaluate: [{env_version: 4}]       # each finished run's model again in Hopper-v4 etc. (eval_envs/)

A run's config is the base, then ``overrides``, ``evaluation``, the setting's keys, the seed
(``train.seed``) and last any overrides given on the command line; "{seed}" in a string value is
the run's seed, and "{sweep_dir}" in ``train.init_from`` the sweep's folder (resolved where the run
trains: the plan, and so the run's config digest, keeps the placeholder). Every run's config is checked
with ``seqrl.config`` before anything runs, so a typo fails at once, naming the spec and the key.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from seqrl.config import (CONFIGS_DIR, ConfigError, ExperimentConfig, deep_merge, fill_added_keys, from_dict, load_yaml,
                          parse_overrides, read_yaml_mapping, resolve_config, unknown_key_error, upgrade_keys,
                          without_execution_keys)
from seqrl.utils.io import json_ready

KINDS = ("dt", "odt")  # the run kinds; ``kind(name)`` gives each one's config class and training function
# config values a kind implies, under everything a spec says (as seqrl.online.load_finetune_config
# does: a model section of an ODT config gets ODT's stochastic head unless it names another)
KIND_DEFAULTS = {
    "dt": {},
    "odt": {"model": {"action_head": "tanh_gaussian"}},
}

SPEC_KEYS = ("name", "description", "kind", "base", "overrides", "grid", "settings", "seeds", "evaluation",
             "resources", "output_dir", "budget", "also_evaluate")
EVALUATION_KEYS = {"every": "train.eval_every", "target_returns": "eval.target_returns", "episodes": "eval.episodes",
                   "interim_episodes": "eval.interim_episodes"}
ALSO_EVALUATE_KEYS = ("env_version", "episodes")  # episodes: default the run's eval.episodes


@dataclass(frozen=True)
class Kind:
    config_class: type
    run: Callable[..., Any]  # called as run(config, run_dir=..., resume=True, progress=False)


def kind(name: str) -> Kind:
    """The config class and the training function of run kind ``name`` (imported here, when a
    sweep needs them, so that reading a spec does not load torch)."""
    if name == "dt":
        from seqrl.offline import train

        return Kind(ExperimentConfig, train)
    if name == "odt":
        from seqrl.config import FinetuneConfig
        from seqrl.online.finetune import finetune

        return Kind(FinetuneConfig, finetune)
    raise ConfigError(f"'kind' must be one of {', '.join(KINDS)}, got {name!r}")


@dataclass(frozen=True)
class Setting:
    name: str  # e.g. "embed_dim=32" or "hopper,context_length=10"
    overrides: dict[str, Any]  # dotted key -> value
    kind: str | None = None  # None: the spec's kind


@dataclass(frozen=True)
class RunPlan:
    name: str  # "<setting>/seed=<seed>", also the run's folder under runs/
    setting: str
    seed: int
    kind: str
    overrides: dict[str, Any]  # the setting's own keys, for tables and legends
    config: dict[str, Any]  # the full, validated config as plain data

    @property
    def config_sha256(self) -> str:
        return config_digest(self.config)

    @property
    def train_steps(self) -> int | None:
        """The run's training steps; None for an ODT run, whose online rounds come after them."""
        return (self.config.get("train") or {}).get("steps") if self.kind == "dt" else None


def config_digest(config: dict[str, Any]) -> str:
    """The sha256 of a run's full config (plain data), as its ``run.json`` and ``done.json`` record it."""
    return hashlib.sha256(json.dumps(config, sort_keys=True).encode()).hexdigest()


@dataclass(frozen=True)
class SweepSpec:
    name: str
    path: Path | None  # None for a spec given as a mapping
    kind: str
    base: dict[str, Any]
    overrides: dict[str, Any]  # nested, applied to every run
    cli_overrides: dict[str, Any]  # nested, given on the command line; applied last
    settings: tuple[Setting, ...]
    seeds: tuple[int, ...]
    evaluation: dict[str, Any]  # nested config keys
    resources: dict[str, float] = field(default_factory=lambda: {"cpus": 1, "gpus": 0})
    output_dir: str | None = None
    description: str = ""
    budget: str = ""
    also_evaluate: tuple[dict[str, int], ...] = ()  # run_sweep: each finished run's model in these versions too
    raw: dict[str, Any] = field(default_factory=dict)  # the spec as written

    @property
    def where(self) -> str:
        return str(self.path) if self.path else f"spec '{self.name}'"

    def default_sweep_dir(self) -> Path:
        return Path(self.output_dir) if self.output_dir else Path("sweeps") / self.name


# ----------------------------------------------------------------------------------------------
# Loading


def load_spec(source: str | Path | dict[str, Any], cli_overrides: list[str] | None = None) -> SweepSpec:
    """Read a spec file (or mapping); ``cli_overrides`` ("section.key=value") apply to every run."""
    if isinstance(source, dict):
        raw, path, root, where = dict(source), None, Path.cwd(), f"spec '{source.get('name', 'sweep')}'"
    else:
        path = resolve_config(source)
        raw = read_yaml_mapping(path, "sweep spec")
        root, where = path.parent, str(path)
    unknown = [k for k in raw if k not in SPEC_KEYS]
    if unknown:
        raise unknown_key_error(where, unknown[0], SPEC_KEYS)
    name = raw.get("name") or (path.stem if path else "sweep")
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.=,+-]+", name):
        raise ConfigError(f"{where}: 'name' must be a plain word (letters, digits, _ . - =), got {name!r}")
    kind = raw.get("kind", "dt")
    if kind not in KINDS:
        raise ConfigError(f"{where}: 'kind' must be one of {', '.join(KINDS)}, got {kind!r}")
    return SweepSpec(
        name=name,
        path=path,
        kind=kind,
        base=_load_base(raw.get("base"), root, where),
        overrides=_parse_overrides_field(raw.get("overrides"), where, "overrides"),
        cli_overrides=parse_overrides(cli_overrides or []),
        settings=_settings(raw, where),
        seeds=_seeds(raw.get("seeds", [0]), where),
        evaluation=_evaluation(raw.get("evaluation"), where),
        resources=_resources(raw.get("resources"), where),
        output_dir=raw.get("output_dir"),
        description=str(raw.get("description", "")).strip(),
        budget=str(raw.get("budget", "")).strip(),
        also_evaluate=_also_evaluate(raw.get("also_evaluate"), where),
        raw=raw,
    )


def _load_base(base: Any, root: Path, where: str) -> dict[str, Any]:
    if base is None:
        return {}
    if isinstance(base, dict):
        return base
    if isinstance(base, str):
        path = Path(base) if Path(base).is_absolute() else root / base
        if not path.exists():
            path = resolve_config(base)  # a shipped config's name, as seqrl train takes
            if not (path.is_file() and path.is_relative_to(CONFIGS_DIR)):
                raise ConfigError(f"{where}: 'base': no such config file {root / base}, nor a shipped config's "
                                  f"name (seqrl configs lists them)")
        return load_yaml(path)
    raise ConfigError(f"{where}: 'base' must be a config's name or file path, or a mapping, got {type(base).__name__}")


def _parse_overrides_field(value: Any, where: str, key: str) -> dict[str, Any]:
    """A mapping of dotted keys, or a list of "section.key=value" strings -> nested dict."""
    if value is None:
        return {}
    if isinstance(value, list):
        if not all(isinstance(item, str) for item in value):
            raise ConfigError(f"{where}: '{key}' as a list must hold 'section.key=value' strings")
        try:
            return parse_overrides(value)
        except ConfigError as exc:
            raise ConfigError(f"{where}: '{key}': {exc}") from None
    if isinstance(value, dict):
        return nest(value)
    raise ConfigError(f"{where}: '{key}' must be a mapping or a list, got {type(value).__name__}")


def dotted_overrides(nested: dict[str, Any], prefix: str = "") -> list[str]:
    """``{"train": {"steps": 10}}`` -> ``["train.steps=10"]``, the inverse of ``parse_overrides``."""
    out = []
    for key, value in nested.items():
        if isinstance(value, dict):
            out += dotted_overrides(value, f"{prefix}{key}.")
        else:
            out.append(f"{prefix}{key}={json.dumps(value) if isinstance(value, (list, bool)) or value is None else value}")
    return out


def nest(dotted: dict[str, Any]) -> dict[str, Any]:
    """``{"model.n_layer": 4, "train.steps": 10}`` -> ``{"model": {"n_layer": 4}, "train": {"steps": 10}}``."""
    nested: dict[str, Any] = {}
    for key, value in dotted.items():
        node = nested
        parts = str(key).split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return upgrade_keys(nested, "sweep spec")


def _settings(raw: dict[str, Any], where: str) -> tuple[Setting, ...]:
    grid = raw.get("grid") or {}
    listed = raw.get("settings") or []
    if not isinstance(grid, dict):
        raise ConfigError(f"{where}: 'grid' must map 'section.key' to a list of values")
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{where}: grid key '{key}' needs a non-empty list of values, got {values!r}")
    if not isinstance(listed, list) or not all(isinstance(s, dict) for s in listed):
        raise ConfigError(f"{where}: 'settings' must be a list of mappings ('section.key': value, optional 'name')")

    grid_keys = list(grid)
    grid_points = [dict(zip(grid_keys, values)) for values in itertools.product(*grid.values())] or [{}]
    list_points = [_listed_setting(s, where) for s in listed] or [({}, None, None)]
    all_keys = grid_keys + [k for point, _, _ in list_points for k in point]
    settings = []
    for (listed_overrides, listed_name, kind), grid_point in itertools.product(list_points, grid_points):
        parts = []
        if listed_overrides or listed_name:
            parts.append(str(listed_name) if listed_name else _describe(listed_overrides, all_keys))
        if grid_point:
            parts.append(_describe(grid_point, all_keys))
        name = ",".join(parts) or "base"
        settings.append(Setting(name, {**listed_overrides, **grid_point}, kind))
    names = [s.name for s in settings]
    duplicate = next((n for n in names if names.count(n) > 1), None)
    if duplicate:
        raise ConfigError(f"{where}: two settings are both named '{duplicate}': give the 'settings' entries distinct names")
    for s in settings:
        if not re.fullmatch(r"[A-Za-z0-9_.=,+-]+", s.name):
            raise ConfigError(f"{where}: setting name '{s.name}' may only hold letters, digits and _ . - = , +")
    return tuple(settings)


def _listed_setting(entry: dict[str, Any], where: str) -> tuple[dict[str, Any], str | None, str | None]:
    """A 'settings' entry -> (its dotted overrides, its name, its kind); 'name' and 'kind' are not config keys."""
    kind = entry.get("kind")
    if kind is not None and kind not in KINDS:
        raise ConfigError(f"{where}: settings entry {entry.get('name', '')!r}: 'kind' must be one of {', '.join(KINDS)}, got {kind!r}")
    overrides = {k: v for k, v in entry.items() if k not in ("name", "kind")}
    return overrides, entry.get("name"), kind


def _describe(point: dict[str, Any], all_keys: list[str]) -> str:
    """``{"model.embed_dim": 32}`` -> "embed_dim=32"; the full key where the short one is ambiguous."""
    short = [k.split(".")[-1] for k in dict.fromkeys(all_keys)]
    out = []
    for key, value in point.items():
        label = key.split(".")[-1]
        if short.count(label) > 1:
            label = key
        out.append(f"{label}={format_value(value)}")
    return ",".join(out)


def format_value(value: Any) -> str:
    """A value as it appears in a folder name: short, readable, no path separators."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (list, tuple)):
        return "-".join(format_value(v) for v in value)
    text = str(value)
    if text.endswith((".hdf5", ".h5", ".yaml", ".yml")):
        text = Path(text).stem
    return re.sub(r"[^A-Za-z0-9_.+-]+", "-", text).strip("-") or "_"


def _seeds(value: Any, where: str) -> tuple[int, ...]:
    if isinstance(value, int) and not isinstance(value, bool):
        if value < 1:
            raise ConfigError(f"{where}: 'seeds' as a count must be >= 1, got {value}")
        return tuple(range(value))
    if isinstance(value, list) and value and all(isinstance(s, int) and not isinstance(s, bool) for s in value):
        if len(set(value)) != len(value):
            raise ConfigError(f"{where}: 'seeds' lists a seed twice: {value}")
        return tuple(value)
    raise ConfigError(f"{where}: 'seeds' must be a count or a non-empty list of integers, got {value!r}")


def _evaluation(value: Any, where: str) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ConfigError(f"{where}: 'evaluation' must be a mapping ({', '.join(EVALUATION_KEYS)})")
    unknown = [k for k in value if k not in EVALUATION_KEYS]
    if unknown:
        raise unknown_key_error(where, unknown[0], EVALUATION_KEYS, "evaluation.")
    return nest({EVALUATION_KEYS[k]: v for k, v in value.items()})


def _also_evaluate(value: Any, where: str) -> tuple[dict[str, int], ...]:
    """``[{env_version: 4, episodes: 100}]``: evaluate each finished run's model again in that
    version of its environment (``python -m research.campaign run`` does; ``seqrl sweep`` ignores the key)."""
    if value is None:
        return ()
    if not isinstance(value, list) or not all(isinstance(e, dict) for e in value):
        raise ConfigError(f"{where}: 'also_evaluate' must be a list of mappings ({', '.join(ALSO_EVALUATE_KEYS)})")
    for entry in value:
        unknown = [k for k in entry if k not in ALSO_EVALUATE_KEYS]
        if unknown:
            raise unknown_key_error(where, unknown[0], ALSO_EVALUATE_KEYS, "also_evaluate.")
        if "env_version" not in entry:
            raise ConfigError(f"{where}: every 'also_evaluate' entry needs 'env_version' (e.g. 4 for Hopper-v4)")
        for key, amount in entry.items():
            if isinstance(amount, bool) or not isinstance(amount, int) or amount < 1:
                raise ConfigError(f"{where}: 'also_evaluate.{key}' must be an integer >= 1, got {amount!r}")
    return tuple(dict(entry) for entry in value)


def _resources(value: Any, where: str) -> dict[str, float]:
    resources = {"cpus": 1, "gpus": 0}
    if value is None:
        return resources
    if not isinstance(value, dict) or any(k not in resources for k in value):
        raise ConfigError(f"{where}: 'resources' must be a mapping with 'cpus' and/or 'gpus'")
    for key, amount in value.items():
        if isinstance(amount, bool) or not isinstance(amount, (int, float)) or amount < 0:
            raise ConfigError(f"{where}: 'resources.{key}' must be a number >= 0, got {amount!r}")
        resources[key] = amount
    if resources["cpus"] <= 0:
        raise ConfigError(f"{where}: 'resources.cpus' must be > 0")
    return resources


# ----------------------------------------------------------------------------------------------
# Expansion and validation


def expand(spec: SweepSpec) -> list[RunPlan]:
    """Every (setting, seed) as a run with its full config, each checked before any runs."""
    common = deep_merge(deep_merge(spec.base, spec.overrides), spec.evaluation)
    plans = []
    for setting in spec.settings:
        for seed in spec.seeds:
            data = deep_merge(common, nest(setting.overrides))
            data = deep_merge(data, {"train": {"seed": seed}})
            data = with_seed(deep_merge(data, spec.cli_overrides), seed)
            name = f"{setting.name}/seed={seed}"
            kind = setting.kind or spec.kind
            config = validate(kind, deep_merge(KIND_DEFAULTS[kind], data), f"{spec.where}: run '{name}'")
            plans.append(RunPlan(name, setting.name, seed, kind, dict(setting.overrides), config))
    return plans


def with_seed(value: Any, seed: int) -> Any:
    """``value`` with "{seed}" in its strings replaced by the run's seed (a setting that starts
    from another run of the same seed: ``train.init_from: "{sweep_dir}/../pretrain/runs/hopper/seed={seed}"``).

    >>> with_seed({"train": {"init_from": "runs/a/seed={seed}", "steps": 3}}, 2)
    {'train': {'init_from': 'runs/a/seed=2', 'steps': 3}}
    """
    if isinstance(value, str):
        return value.replace("{seed}", str(seed))
    if isinstance(value, dict):
        return {k: with_seed(v, seed) for k, v in value.items()}
    if isinstance(value, list):
        return [with_seed(v, seed) for v in value]
    return value


def validate(kind_name: str, data: dict[str, Any], where: str) -> dict[str, Any]:
    """The run's config, checked and completed with defaults, as plain data."""
    config = from_dict(kind(kind_name).config_class, data, where)
    return config.to_dict() if hasattr(config, "to_dict") else json.loads(json.dumps(dataclasses.asdict(config)))


def ran_as_planned(run_dir: str | Path, done: dict[str, Any], config: dict[str, Any]) -> bool:
    """Whether a finished run (its ``done.json`` is ``done``) ran ``config``, a plan's: the hash it
    recorded is the config's, or the ``config.yaml`` it wrote is that config, but for how it
    computed (``seqrl.config.EXECUTION_KEYS``: the precision, threads, device, checkpoint interval), once renamed
    settings take their new names and settings added since take the value the run had before
    they existed (``seqrl.config.ADDED_KEYS``: a run made before a rename or such an addition is
    not a different run; any other setting it does not name makes it one, as a new setting may
    change what runs)."""
    if done.get("config_sha256") == config_digest(config):
        return True
    path = Path(run_dir) / "config.yaml"
    try:
        written = fill_added_keys(upgrade_keys(read_yaml_mapping(path), str(path), warn=False))
    except (OSError, ConfigError):
        return False
    return without_execution_keys(json_ready(written)) == without_execution_keys(config)


def config_from_dict(kind_name: str, data: dict[str, Any]):
    return from_dict(kind(kind_name).config_class, data, "run config")
