"""The ``seqrl`` command line. Each subcommand calls one function of the Python API.

    seqrl train [CONFIG] [section.key=value ...] [--run-dir DIR] [--resume] [--init-from RUN_OR_MODEL]   (CONFIG: dt/hopper-medium or a YAML path)
    seqrl eval CHECKPOINT [eval.key=value ...] [--env ENV] [--targets R ...] [--episodes N]
    seqrl finetune [CONFIG.yaml] [section.key=value ...] [--from CHECKPOINT] [--run-dir DIR] [--resume]
    seqrl data stats DATASET
    seqrl data list
    seqrl data make NAME [--seed S] [--transitions N] [--hdf5 PATH]   (MuJoCo levels; Atari: breakout-dqn-replay-v5 ...)
    seqrl sac train ENV_ID --run-dir DIR [--steps N] [--seed S]
    seqrl sac ship RUN_DIR (--out DIR | --into-package) [--force]
    seqrl atari learn GAME --run-dir DIR [--steps N] [--seed S] [--record-dir DIR] [--continue-from STAGE]
    seqrl atari stage RUN_DIR --out DIR   (the run's checkpoint as a stage file that --continue-from starts from)
    seqrl import-hf HF_DIR OUT_DIR [--env ENV] [--state-stats stats.json] [--return-scale 1000]
    seqrl export-hf CHECKPOINT OUT_DIR
    seqrl sweep SPEC.yaml [section.key=value ...] [--workers N] [--backend local|ray] [--runs GLOB] [--finish-by HH:MM] [--dry-run]
    seqrl report SWEEP_DIR | RUN_DIR [RUN_DIR ...]
    seqrl configs
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

USER_ERRORS: tuple[type[BaseException], ...] = ()


def _user_errors() -> tuple[type[BaseException], ...]:
    from seqrl.config import ConfigError
    from seqrl.data.dataset import DatasetError
    from seqrl.envs.make import EnvError
    from seqrl.training.checkpoint import CheckpointError
    from seqrl.training.trainer import TrainingDiverged
    from seqrl.utils.extras import MissingExtra
    from seqrl.utils.runs import RunFolderError

    return (ConfigError, DatasetError, EnvError, CheckpointError, MissingExtra, RunFolderError, TrainingDiverged, OSError)


def _error_line(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.filename is not None and not isinstance(exc, FileNotFoundError):
        return f"{exc.filename}: {exc.strerror or exc}"  # e.g. a full disk: the file it could not write
    return str(exc).splitlines()[0] if str(exc) else exc.__class__.__name__


# ----------------------------------------------------------------------------------------------
# train / eval


def cmd_train(args) -> int:
    from seqrl import api
    from seqrl.config import ConfigError, load_config

    config_path, overrides = args.config, list(args.overrides)
    if config_path and "=" in config_path and not config_path.endswith((".yaml", ".yml")):
        config_path, overrides = None, [config_path, *overrides]
    if args.resume and args.run_dir and config_path is None and not overrides:
        config_path = Path(args.run_dir) / "config.yaml"  # `seqrl train --run-dir R --resume`: R's own config
        if not config_path.exists():
            raise ConfigError(f"{config_path}: no such file (is {args.run_dir} a seqrl train run folder?)")
    config = load_config(config_path, overrides)
    result = api.train(config, run_dir=args.run_dir, resume=args.resume, progress=not args.no_progress, log=say,
                       init_from=args.init_from)
    return _print_train_result(result)


def say(line: str) -> None:
    """Print a line now (under any progress bar), so that a user sees it while the run goes on."""
    from tqdm import tqdm

    tqdm.write(line)
    sys.stdout.flush()


def output_file(path: str | None, suffixes: tuple[str, ...], option: str) -> Path | None:
    """A file a command will write, checked before its work: not a folder, and with the suffix of
    what it will hold, so that a slip such as ``--plot notes.md`` does not replace another file."""
    from seqrl.config import ConfigError

    if path is None:
        return None
    out = Path(path)
    if out.is_dir():
        raise ConfigError(f"{option} {out}: is a folder (name the {suffixes[0]} file to write)")
    if out.suffix.lower() not in suffixes:
        raise ConfigError(f"{option} {out}: expected a {' or '.join(suffixes)} file name")
    return out


def output_folder(path: str | None, option: str) -> str | None:
    """A folder a command will write into, checked before its work: not an existing file."""
    from seqrl.config import ConfigError

    if path is not None and Path(path).exists() and not Path(path).is_dir():
        raise ConfigError(f"{option} {path}: is a file, not a folder")
    return path


def _print_train_result(result) -> int:
    print(f"\nrun folder: {result.run_dir}")
    if result.final is not None:
        print(f"\nEvaluation of {result.final.env_id} after {result.final.extra.get('step')} training steps:\n")
        print(result.final.table())
    return 0


def cmd_quickstart(args) -> int:
    from seqrl import api

    sizes = [f"{key}={value}" for key, value in (("train.steps", args.steps), ("eval.episodes", args.episodes))
             if value is not None]
    result = api.quickstart([*sizes, *args.overrides], run_dir=args.run_dir, progress=not args.no_progress,
                            transitions=args.transitions, log=say)
    _print_train_result(result)
    print(f"\nNext: seqrl eval {result.run_dir} --episodes 100            # the paper's evaluation of this model"
          f"\n      seqrl eval {result.run_dir} --video {result.run_dir / 'videos'}   # watch it (GIFs)"
          f"\n      seqrl report {result.run_dir}                 # its learning curves and tables"
          f"\n      seqrl train dt/hopper-medium                   # the paper's 100k steps (seqrl configs lists more)")
    return 0


def cmd_eval(args) -> int:
    from seqrl import api

    output = output_file(args.output, (".json",), "--output")
    state_mean = state_std = None
    if args.state_stats:
        from seqrl.interop.huggingface import load_state_stats

        state_mean, state_std = load_state_stats(args.state_stats)
    result = api.evaluate_checkpoint(
        args.checkpoint,
        env_id=args.env,
        target_returns=tuple(args.targets) if args.targets else None,
        episodes=args.episodes,
        max_episode_steps=args.max_episode_steps,
        seed=args.seed,
        vector_env=args.vector_env,
        device=args.device,
        state_mean=state_mean,
        state_std=state_std,
        return_scale=args.return_scale,
        precision=args.precision,
        progress=not args.no_progress,
        deterministic={"mean": True, "sample": False, None: None}[args.actions],
        overrides=list(args.overrides),
        env_kwargs=None if args.observe_as is None else {"observe_as": args.observe_as},
        video_dir=args.video,
        video_episodes=args.video_episodes,
    )
    if output:
        result.save(output)
    scored = {(e["target_return"], e["seed"]): e["return"] for e in result.episodes}
    for video in result.extra.get("videos", []):
        same = scored.get((video["target_return"], video["seed"])) == video["return"]
        print(f"video: {video['path']} (target {video['target_return']:g}, episode seed {video['seed']}: "
              f"return {video['return']:.1f}, {video['length']} steps" + ("" if same else
              "; not the scored episode: sampled actions draw their noise again") + ")")
    observed_as = (result.extra.get("env_kwargs") or {}).get("observe_as")
    if observed_as and args.observe_as is None:
        print(f"{result.env_id} observed as {observed_as}, the version the model was trained on (--observe-as)")
    print(f"{result.env_id}: {result.env_steps} environment steps in {result.seconds:.1f} s\n")
    print(result.table())
    return 0


def cmd_finetune(args) -> int:
    from seqrl.online import finetune, load_finetune_config

    config_path, overrides = args.config, list(args.overrides)
    if config_path and "=" in config_path and not config_path.endswith((".yaml", ".yml")):
        config_path, overrides = None, [config_path, *overrides]
    config = load_finetune_config(config_path, overrides, init_from=args.init_from)
    result = finetune(config, run_dir=args.run_dir, resume=args.resume, progress=not args.no_progress,
                      stop_after_rounds=args.stop_after_rounds, log=say)
    print(f"\nrun folder: {result.run_dir}")
    for title, evaluation in (("Before online finetuning", result.initial), ("After online finetuning", result.final)):
        if evaluation is not None:
            print(f"\n{title} (round {evaluation.extra['round']}, {evaluation.extra['online_env_steps']} online steps):\n")
            print(evaluation.table())
    if result.plot is not None:
        print(f"\nreturn vs. online samples: {result.plot}")
    return 0


# ----------------------------------------------------------------------------------------------
# data


def format_stats_table(rows: list[tuple[str, dict]]) -> str:
    lines = [
        "| dataset | episodes | transitions | return min | return max | return mean | return std | length min | length max | length mean |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for name, s in rows:
        lines.append(
            f"| {name} | {s['episodes']} | {s['transitions']} | {s['return_min']:.1f} | {s['return_max']:.1f} "
            f"| {s['return_mean']:.1f} | {s['return_std']:.1f} | {s['length_min']} | {s['length_max']} | {s['length_mean']:.1f} |"
        )
    return "\n".join(lines)


def cmd_data_stats(args) -> int:
    from seqrl.setup import load_dataset

    plot = output_file(args.plot, (".png",), "--plot")
    datasets = [(spec, load_dataset(spec)) for spec in args.datasets]
    rows = [(spec, dataset.statistics()) for spec, dataset in datasets]
    if args.json:
        print(json.dumps({name: s for name, s in rows}, indent=2))
    else:
        print(format_stats_table(rows))
    if plot:
        from seqrl.data.plots import plot_episode_distributions

        print(f"episode returns and lengths: {plot_episode_distributions(datasets, plot)}", file=sys.stderr)
    return 0


def cmd_data_list(args) -> int:
    from seqrl.collection import datasets

    print(datasets.listing())
    return 0


def cmd_data_make(args) -> int:
    from seqrl.collection import atari, datasets
    from seqrl.data.dataset import DatasetError
    from seqrl.data.formats import dataset_exists

    if args.if_missing and args.overwrite:
        raise DatasetError("--if-missing and --overwrite: pass one of them")
    if args.if_missing and dataset_exists(args.name):
        print(f"{args.name}: already in the Minari store, left as it is")
        return 0
    if atari.is_atari_dataset_name(args.name):
        if args.hdf5:
            raise DatasetError("--hdf5: Atari datasets are written to Minari only (single frames, stacked at sampling time)")
        path = atari.make_dataset(args.name, seed=args.seed, transitions=args.transitions, num_envs=args.num_envs,
                                  epsilon=args.epsilon, overwrite=args.overwrite, progress=not args.no_progress,
                                  source=args.source)
        print(f"wrote {path}")
        return 0
    path = datasets.make_dataset(
        args.name,
        seed=args.seed,
        **({} if args.transitions is None else {"transitions": args.transitions}),
        num_envs=args.num_envs,
        hdf5_path=args.hdf5,
        overwrite=args.overwrite,
        progress=not args.no_progress,
        if_missing=args.if_missing,  # another process may have made it meanwhile: it waits for that one
    )
    print(f"wrote {path}")
    return 0


def cmd_data_export(args) -> int:
    from seqrl.data.dataset import DatasetError
    from seqrl.data.formats import unterminated_tail, write_d4rl_hdf5
    from seqrl.setup import load_dataset

    output = output_file(args.output, (".hdf5", ".h5", ".hdf"), "OUTPUT")
    if output.exists() and not args.overwrite:
        raise DatasetError(f"{output}: exists already (pass --overwrite to replace it)")
    dataset = load_dataset(args.dataset)
    out = write_d4rl_hdf5(dataset, output, tail_timeout=args.tail_timeout)
    n, episodes, tail = dataset.num_transitions, dataset.num_episodes, unterminated_tail(dataset)
    print(f"wrote {out} ({n} transitions, {episodes} episodes)")
    if tail and args.tail_timeout:
        print(f"its last {tail} transitions (cut at the dataset's size) end with a timeout (--tail-timeout): "
              f"readers that split at terminals/timeouts see all {episodes} episodes")
    elif tail:
        print(f"note: its last {tail} transitions (cut at the dataset's size) end with neither terminals nor timeouts "
              f"set: D4RL-style readers (CORL's among them) drop them and see {episodes - 1} episodes of "
              f"{n - tail} transitions; --tail-timeout marks the cut as a timeout, so that they keep it")
    return 0


# ----------------------------------------------------------------------------------------------
# Hugging Face checkpoints


def cmd_import_hf(args) -> int:
    from seqrl.data.dataset import DatasetError
    from seqrl.interop import huggingface as hf
    from seqrl.training.checkpoint import load_model

    state_mean = state_std = None
    if args.state_stats and args.dataset:
        raise DatasetError("pass --state-stats or --dataset, not both")
    if args.state_stats:
        state_mean, state_std = hf.load_state_stats(args.state_stats, hf.read_hf_config(Path(args.hf_dir))["state_dim"])
    elif args.dataset:
        from seqrl.data.transforms import state_statistics
        from seqrl.setup import load_dataset

        state_mean, state_std = state_statistics(load_dataset(args.dataset).observations)
    out = hf.import_hf_checkpoint(args.hf_dir, args.out_dir, env_id=args.env, state_mean=state_mean, state_std=state_std,
                                  return_scale=args.return_scale, target_returns=tuple(args.targets or ()),
                                  context_length=args.context_length, overwrite=args.overwrite)
    _, info = load_model(out)
    print(f"wrote {out} (env {info.get('env_id') or 'not set: pass --env to seqrl eval'}, return scale {info['return_scale']:g})")
    if info.get("state_mean") is None:
        print("note: no state statistics given: the model sees raw observations "
              "(published models give state_mean/state_std in their model cards; pass them with --state-stats)")
    return 0


def cmd_export_hf(args) -> int:
    from seqrl.interop import export_hf_checkpoint

    try:
        from transformers.utils import logging as hf_logging

        hf_logging.disable_progress_bar()
    except ImportError:
        pass  # export_hf_checkpoint says what to install
    out = export_hf_checkpoint(args.checkpoint, args.out_dir, overwrite=args.overwrite)
    print(f"wrote {out} (load it with transformers.DecisionTransformerModel.from_pretrained)")
    return 0


# ----------------------------------------------------------------------------------------------
# SAC behaviour policies


def cmd_sac_train(args) -> int:
    import os

    if args.threads:
        # XLA reads its thread settings at import time
        os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
    from seqrl.behaviour.sac import SACConfig, SACRun
    from seqrl.config import ConfigError

    overrides = {"env_id": args.env_id, "seed": args.seed}
    if args.steps:
        overrides["total_steps"] = args.steps
    try:
        config = SACConfig.from_dict(overrides)
    except (ValueError, TypeError) as exc:
        raise ConfigError(str(exc)) from None
    SACRun(config, args.run_dir).train(progress=not args.no_progress)
    return 0


def cmd_sac_pack(args) -> int:
    from seqrl.behaviour.sac_pack import pack_run

    print(f"packed {pack_run(args.run_dir, args.out)}")
    return 0


def cmd_sac_ship(args) -> int:
    from seqrl.behaviour.ship import ShipError, package_policy_dir, ship_policies

    if args.out is None and not args.into_package:  # (argparse refuses both)
        raise ShipError("pass --out DIR, or --into-package to replace the policies shipped in seqrl/policies/<env>/")
    out = package_policy_dir(args.run_dir) if args.into_package else args.out
    manifest = ship_policies(args.run_dir, out, episodes=args.episodes, progress=not args.no_progress,
                             force=args.force)
    print(f"wrote {out}")
    print(json.dumps({k: manifest[k] for k in ("env_id", "medium", "expert", "trained_steps")}, indent=2))
    return 0


def cmd_configs(args) -> int:
    from seqrl.config import CONFIGS_DIR, shipped_configs

    rows = shipped_configs()
    width = max(len(name) for name, _ in rows)
    for name, about in rows:
        print(f"{name:<{width}}  {about}".rstrip())
    print(f"\n{len(rows)} configs in {CONFIGS_DIR}; pass a name (seqrl train dt/hopper-medium) or a YAML path")
    return 0


# ----------------------------------------------------------------------------------------------
# sweeps and reports


def cmd_sweep(args) -> int:
    from seqrl.experiments import run_sweep
    from seqrl.experiments.timing import parse_finish_by

    result = run_sweep(args.spec, sweep_dir=output_folder(args.sweep_dir, "--sweep-dir"), workers=args.workers, backend=args.backend,
                       dry_run=args.dry_run, overrides=list(args.overrides), ray_address=args.ray_address, runs=args.runs,
                       finish_by=parse_finish_by(args.finish_by) if args.finish_by else None)
    if args.dry_run:
        print(result.table())
        print(f"\n{result.summary()} (dry run: nothing was written)")
        if result.missing_datasets:
            print(f"\n{result.missing_report()}")
        return 0
    if result.failed:
        print(f"seqrl: {len(result.failed)} of {len(result.outcomes)} runs failed (see failed.json in each):", file=sys.stderr)
        for outcome in result.failed:
            print(f"  {outcome.name}: {outcome.error}", file=sys.stderr)
        return 1
    return 0


def cmd_report(args) -> int:
    from seqrl.experiments import make_report

    report = make_report(args.folders, output_dir=output_folder(args.output_dir, "--output-dir"))
    print(report.markdown)
    print(f"wrote {report.path} and {len(report.plots)} plots")
    return 0


# ----------------------------------------------------------------------------------------------


VECTOR_ENV_HELP = ("eval.vector_env (default: the run's): auto is sync (measured the fastest: BENCHMARKS.md, eval-real); "
                   "sync steps every episode in this process; pipelined steps "
                   "half the episodes in a worker while the model acts for the other half, which pays only with a "
                   "spare core (on one core it is slower than sync); async: a process per copy")


class Parser(argparse.ArgumentParser):
    """argparse's parser, whose error for a mistyped subcommand ends with a guess."""

    def error(self, message: str):
        from seqrl.utils.names import did_you_mean

        choice = re.search(r"invalid choice: '([^']*)' \(choose from (.*)\)$", message)
        if choice:
            message += did_you_mean(choice.group(1), re.findall(r"'([^']*)'", choice.group(2)))
        super().error(message)


def option_guess(typed: str, known: list[str]) -> str:
    """"; did you mean '--x'?" for a mistyped long option: ``_`` for ``-``, a near spelling, or the
    one option that starts with its first word (``--target-return``: ``--targets``)."""
    from seqrl.utils.names import did_you_mean

    typed = typed.split("=")[0]
    hyphens = typed.replace("_", "-")
    if hyphens != typed and hyphens in known:
        return f"; did you mean '{hyphens}'?"
    first_word = hyphens.lstrip("-").split("-")[0]
    starting = [k for k in known if first_word and k.lstrip("-").startswith(first_word)]
    return did_you_mean(typed, known) or (f"; did you mean '{starting[0]}'?" if len(starting) == 1 else "")


def _chosen_parser(parser: argparse.ArgumentParser, argv: list[str]) -> argparse.ArgumentParser:
    """The (sub)parser of the command ``argv`` names: ``seqrl data make ...`` -> data make's."""
    for token in argv:
        subparsers = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if not subparsers:
            break
        parser = subparsers[0].choices.get(token, parser)
    return parser


def override_guess(typed: str, value: str, keys: list[str]) -> str:
    """"; did you mean 'train.steps=1000'?" for ``--steps 1000``: an option named as a config key
    (or a common short name of one, ``--lr``), which these commands take as ``section.key=value``."""
    from seqrl.utils.names import COMMON_SHORT_NAMES

    name = typed.split("=")[0].lstrip("-").replace("-", "_")
    name = COMMON_SHORT_NAMES.get(name, name)
    matches = [k for k in keys if k.rsplit(".", 1)[-1] == name]
    return "; did you mean " + " or ".join(f"'{k}={value}'" for k in matches) + "?" if matches else ""


def _command_keys(command: argparse.ArgumentParser) -> list[str]:
    """The ``section.key`` overrides ``command`` takes (none where it takes no overrides)."""
    from seqrl.config import ExperimentConfig, config_keys

    if not any(action.dest == "overrides" for action in command._actions):
        return []
    if command.prog.endswith(("finetune", "sweep", " run")):  # ODT keys too (a sweep of specs: research.campaign run)
        from seqrl.config import FinetuneConfig

        return config_keys(FinetuneConfig())
    keys = config_keys(ExperimentConfig())
    return [k for k in keys if k.startswith("eval.")] if command.prog.endswith("eval") else keys


def _unrecognized(parser: argparse.ArgumentParser, argv: list[str], extra: list[str]) -> None:
    command = _chosen_parser(parser, argv)
    known = [o for action in command._actions for o in action.option_strings if o.startswith("--")]
    at = next((i for i, a in enumerate(extra) if a.startswith("--")), None)
    guess = ""
    if at is not None:
        typed = extra[at]
        following = extra[at + 1] if at + 1 < len(extra) and not extra[at + 1].startswith("-") else "..."
        value = typed.split("=", 1)[1] if "=" in typed else following
        guess = option_guess(typed, known) or override_guess(typed, value, _command_keys(command))
    command.error(f"unrecognized arguments: {' '.join(extra)}{guess}")


def build_parser() -> argparse.ArgumentParser:
    from seqrl._version import __version__

    parser = Parser(prog="seqrl", description="Reinforcement learning as sequence modeling.")
    parser.add_argument("--version", action="version", version=f"seqrl {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in (add_train_parsers, add_finetune_parser, add_data_parser, add_sac_parser, add_atari_parser,
                add_interop_parsers, add_sweep_parsers):
        add(sub)
    return parser


def add_train_parsers(sub) -> None:
    """seqrl train, quickstart and eval."""
    from seqrl.envs import VECTOR_ENV_MODES
    from seqrl.evaluation import EVAL_PRECISIONS

    p = sub.add_parser("train", help="train a Decision Transformer on an offline dataset")
    p.add_argument("config", nargs="?", help="a shipped config's name (dt/hopper-medium: see seqrl configs) "
                   "or a YAML file; omitted: the built-in defaults")
    p.add_argument("overrides", nargs="*", help="section.key=value overrides, e.g. train.steps=1000")
    p.add_argument("--run-dir", help="the run's folder (default: runs/<name>_<dataset>_seed<seed>_<time>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --run-dir from its last checkpoint")
    p.add_argument("--init-from", metavar="RUN_OR_MODEL", help="start from this run's model (a run, model or "
                   "checkpoints/step_* folder): all of it, or its transformer body for other observation or action "
                   "sizes (same as train.init_from=...)")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("quickstart", help="make hopper-medium-v5 if needed, train a DT briefly, evaluate")
    p.add_argument("overrides", nargs="*", help="section.key=value, e.g. train.steps=100000 eval.episodes=100")
    p.add_argument("--run-dir")
    p.add_argument("--transitions", type=int, default=1_000_000, help="size of the dataset made on first use")
    p.add_argument("--steps", type=int, help="training steps (default 2000; the same as train.steps=N)")
    p.add_argument("--episodes", type=int, help="evaluation episodes per target return (default 10; eval.episodes=N)")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_quickstart)

    p = sub.add_parser("eval", help="evaluate a saved model in its environment",
                       description="Evaluation settings: the run's own eval section (seqrl/config.py's EvalConfig "
                       "defaults for a model without one), then eval.key=value overrides, then the options given.")
    p.add_argument("checkpoint", help="a run folder, its model/ folder, or a checkpoints/step_* folder")
    p.add_argument("overrides", nargs="*", help="eval.key=value overrides, e.g. eval.episodes=100 eval.seed=0")
    p.add_argument("--env", help="environment id (eval.env_id; default: the one the checkpoint was trained for)")
    p.add_argument("--observe-as", metavar="ENV_ID", help="play --env observing as this version does, for a model "
                   "trained there (seqrl.envs.versions: Ant-v4 as Ant-v5; default: as the model's own version "
                   "when --env's observations differ from it)")
    p.add_argument("--targets", type=float, nargs="+", help="target returns (eval.target_returns; default: the checkpoint's)")
    p.add_argument("--episodes", type=int, help="episodes per target return (eval.episodes; default: the run's)")
    p.add_argument("--video", metavar="DIR", help="also write the first --video-episodes episodes of each target "
                   "return, played again rendering, as GIF files in DIR (MuJoCo renders offscreen with MUJOCO_GL=egl)")
    p.add_argument("--video-episodes", type=int, default=1, metavar="N", help="episodes per target for --video "
                   "(default: %(default)s)")
    p.add_argument("--max-episode-steps", "--max-episode-len", dest="max_episode_steps", type=int,
                   help="eval.max_episode_steps (default: the run's; --max-episode-len: its old name)")
    p.add_argument("--seed", type=int, help="eval.seed (default: the run's)")
    p.add_argument("--vector-env", choices=VECTOR_ENV_MODES, help=VECTOR_ENV_HELP)
    p.add_argument("--device", default="auto")
    p.add_argument("--precision", choices=EVAL_PRECISIONS,
                   help="eval.precision (default: the run's): auto is bf16 on hardware with native bf16 (AMX or AVX-512 "
                   "bf16 CPUs, CUDA 8.0+) for a bf16-trained model or vector observations, else fp32")
    p.add_argument("--state-stats", help="JSON with state_mean/state_std to use instead of the checkpoint's")
    p.add_argument("--actions", choices=["mean", "sample"],
                   help="mean/argmax or sampled actions (default: as the run's eval.deterministic)")
    p.add_argument("--return-scale", type=float)
    p.add_argument("--output", help="write the per-episode results to this JSON file")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_eval)


def add_finetune_parser(sub) -> None:
    """seqrl finetune."""
    p = sub.add_parser("finetune", help="Online Decision Transformer: pretrain offline, finetune online")
    p.add_argument("config", nargs="?", help="a shipped config's name (odt/hopper-medium: see seqrl configs) "
                   "or a YAML file; omitted: the built-in defaults")
    p.add_argument("overrides", nargs="*", help="section.key=value overrides, e.g. online.rounds=10")
    p.add_argument("--from", dest="init_from", help="start from this model folder (same as online.init_from=...)")
    p.add_argument("--run-dir", help="the run's folder (default: runs/<name>_<dataset>_seed<seed>_<time>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --run-dir from its last checkpoint")
    p.add_argument("--stop-after-rounds", type=int, help="checkpoint and stop after this many rounds (--resume continues)")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_finetune)


def add_data_parser(sub) -> None:
    """seqrl data stats|list|make|export."""
    data = sub.add_parser("data", help="offline datasets").add_subparsers(dest="data_command", required=True)
    p = data.add_parser("stats", help="episodes, transitions, return and length statistics")
    p.add_argument("datasets", nargs="+", help="D4RL HDF5 path, Minari folder or Minari id")
    p.add_argument("--json", action="store_true")
    p.add_argument("--plot", metavar="PNG", help="also draw each dataset's episode returns and lengths (histograms)")
    p.set_defaults(func=cmd_data_stats)
    p = data.add_parser("list", help="datasets in the local Minari store, and those seqrl can make")
    p.set_defaults(func=cmd_data_list)
    p = data.add_parser("make", help="make a D4RL-style dataset from a shipped behaviour policy")
    p.add_argument("name", help="e.g. hopper-medium-v5 (see `seqrl data list`), or an Atari <game>-<level>-v5: "
                   "breakout-dqn-replay-v5, -ppo-replay-, -random-, -epsilon-greedy- (pass --transitions)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--transitions", type=int, help="default: 1M (MuJoCo), 500k (Atari mixed), 100k (Atari expert), "
                   "50k (other Atari levels)")
    p.add_argument("--num-envs", type=int, default=32)
    p.add_argument("--hdf5", help="also write a D4RL-layout HDF5 file here")
    p.add_argument("--epsilon", type=float, help="random-action probability of Atari epsilon-greedy (default 0.1) and "
                   "expert (0.01) datasets")
    p.add_argument("--source", help="Atari mixed and expert: the learning run's folder (its log) or a folder of its "
                   "stages (default: training/atari/<game>_seed0/stages of a checkout)")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--if-missing", action="store_true",
                   help="do nothing (and succeed) when the store already has the dataset: for scripts that resume")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_data_make)
    p = data.add_parser("export", help="write any dataset seqrl reads as a D4RL-layout HDF5 file (Atari frame "
                        "datasets: single frames and their stacking, read back as the same dataset)")
    p.add_argument("dataset")
    p.add_argument("output")
    p.add_argument("--tail-timeout", action="store_true",
                   help="mark the last step of an unterminated final episode (the cut at the dataset's size) as a "
                   "timeout, so that D4RL-style readers keep it as an episode")
    p.add_argument("--overwrite", action="store_true", help="replace OUTPUT if it exists")
    p.set_defaults(func=cmd_data_export)


def add_sac_parser(sub) -> None:
    """seqrl sac train|pack|ship."""
    sac = sub.add_parser("sac", help="train behaviour policies with SAC").add_subparsers(dest="sac_command", required=True)
    p = sac.add_parser("train", help="train (or resume) a SAC run")
    p.add_argument("env_id")
    p.add_argument("--run-dir", required=True)
    p.add_argument("--steps", type=int)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1, help="1 pins XLA to one thread (two runs side by side)")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_sac_train)
    p = sac.add_parser("pack", help="copy a run's record (config, log, float16 snapshots; no learner "
                       "checkpoint) to commit it")
    p.add_argument("run_dir")
    p.add_argument("out")
    p.set_defaults(func=cmd_sac_pack)
    p = sac.add_parser("ship", help="pick the medium/expert policies of a run and write them (into the package "
                       "with --into-package)")
    p.add_argument("run_dir")
    target = p.add_mutually_exclusive_group()
    target.add_argument("--out", help="target folder")
    target.add_argument("--into-package", action="store_true",
                        help="replace seqrl/policies/<env>/ in the installed package (what `seqrl data make` uses)")
    p.add_argument("--force", action="store_true", help="ship picks that miss their levels (medium within 25%% of "
                   "its target, expert at least 80%% of its own)")
    p.add_argument("--episodes", type=int, default=20, help="episodes per candidate measurement")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_sac_ship)


# ----------------------------------------------------------------------------------------------
# Atari behaviour learners, their whole runs logged


def cmd_atari_learn(args) -> int:
    from seqrl.behaviour.atari_learn_config import AtariLearnConfig
    from seqrl.behaviour.atari_learning import AtariLearningRun
    from seqrl.config import ConfigError

    if args.threads < 1:
        raise ConfigError(f"--threads {args.threads}: must be >= 1")
    run_dir = output_folder(args.run_dir, "--run-dir")
    record_dir = output_folder(args.record_dir, "--record-dir")
    cfg = AtariLearnConfig(game=args.game, seed=args.seed, total_steps=args.steps, shard_rollouts=args.shard_rollouts,
                           precision=args.precision)
    AtariLearningRun(cfg, run_dir, record_dir, args.continue_from).train(progress=not args.no_progress, log=say, threads=args.threads)
    return 0


def cmd_atari_stage(args) -> int:
    from seqrl.behaviour.atari_learn_config import AtariLearnConfig
    from seqrl.behaviour.atari_learning import AtariLearningRun
    from seqrl.config import ConfigError
    from seqrl.utils.io import read_json

    config = Path(args.run_dir) / "config.json"
    if not config.is_file():
        raise ConfigError(f"RUN_DIR {args.run_dir}: not an Atari learning run (no config.json)")
    cfg = AtariLearnConfig.from_dict(read_json(config, ConfigError))
    path = AtariLearningRun(cfg, args.run_dir).write_stage(output_folder(args.out, "--out"))
    say(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")
    return 0


def add_atari_parser(sub) -> None:
    """seqrl atari learn."""
    atari = sub.add_parser("atari", help="Atari behaviour learners whose whole run is logged")
    atari = atari.add_subparsers(dest="atari_command", required=True)
    p = atari.add_parser("learn", help="start a logged PPO run (rl-zoo3's Atari settings), or resume it from its "
                         "last checkpoint")
    p.add_argument("game", help="breakout, pong, qbert or seaquest")
    p.add_argument("--run-dir", required=True, help="the run's folder (log/, checkpoint/, snapshots/, curve.json); "
                   "a folder with a checkpoint is resumed")
    p.add_argument("--steps", type=int, default=10_000_000, help="environment steps in all (default: %(default)s, zoo's)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--shard-rollouts", type=int, default=16, help="a log shard and a checkpoint every N rollouts "
                   "(1024 steps each; default: %(default)s)")
    p.add_argument("--record-dir", help="also write curve.json and curve.png here (e.g. training/atari/breakout_seed0)")
    p.add_argument("--continue-from", metavar="STAGE", help="start a new --run-dir from this stage file (seqrl atari "
                   "stage) instead of from scratch")
    p.add_argument("--precision", default="auto", help="the CNN's precision: fp32, bf16 or auto (bf16 where the CPU "
                   "computes it natively; default)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default: %(default)s)")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_atari_learn)
    p = atari.add_parser("stage", help="write a run's latest checkpoint as a stage file (float16 policy and the "
                         "episode history: small enough to commit), which --continue-from starts a run from")
    p.add_argument("run_dir", metavar="RUN_DIR", help="a learning run's folder (not running)")
    p.add_argument("--out", required=True, help="the folder to write stage_<step>.safetensors into "
                   "(e.g. training/atari/breakout_seed0/stages)")
    p.set_defaults(func=cmd_atari_stage)


def add_interop_parsers(sub) -> None:
    """seqrl import-hf and export-hf."""
    p = sub.add_parser("import-hf", help="import a Hugging Face transformers DecisionTransformerModel folder")
    p.add_argument("hf_dir", help="a folder with config.json and model.safetensors or pytorch_model.bin")
    p.add_argument("out_dir", help="the seqrl model folder to write (seqrl eval OUT_DIR evaluates it)")
    p.add_argument("--env", help="environment id the model acts in, e.g. Hopper-v5")
    p.add_argument("--state-stats", help="JSON with state_mean/state_std (from the model card)")
    p.add_argument("--dataset", help="compute state_mean/state_std from this dataset instead")
    p.add_argument("--return-scale", type=float, help="returns-to-go are divided by this (default: 1000 for MuJoCo)")
    p.add_argument("--targets", type=float, nargs="+", help="default target returns (default: the environment's)")
    p.add_argument("--context-length", type=int, help="timesteps the model sees (default 20, the published models')")
    p.add_argument("--overwrite", action="store_true")
    p.set_defaults(func=cmd_import_hf)
    p = sub.add_parser("export-hf", help="export a seqrl checkpoint as a Hugging Face transformers folder")
    p.add_argument("checkpoint", help="a run folder, its model/ folder, or a checkpoints/step_* folder")
    p.add_argument("out_dir")
    p.add_argument("--overwrite", action="store_true")
    p.set_defaults(func=cmd_export_hf)


def add_sweep_parsers(sub) -> None:
    """seqrl sweep, report and configs."""
    p = sub.add_parser("sweep", help="run a study: every setting x seed of a sweep spec, each in its own folder")
    p.add_argument("spec", help="a shipped spec's name (studies/layers: see seqrl configs) or a YAML file")
    p.add_argument("overrides", nargs="*", help="section.key=value for every run, e.g. train.steps=1000")
    p.add_argument("--workers", type=int, help="runs at once (default: half the cores; with Ray: all, placed by Ray)")
    p.add_argument("--backend", choices=["local", "ray"], default="local")
    p.add_argument("--dry-run", action="store_true", help="validate and list the runs, run nothing")
    p.add_argument("--sweep-dir", help="the sweep's folder (default: the spec's output_dir, else sweeps/<name>)")
    p.add_argument("--ray-address", help="Ray cluster to use (default: RAY_ADDRESS, else a local instance)")
    p.add_argument("--runs", action="append", metavar="PATTERN",
                   help="only the runs whose name (SETTING/seed=N) matches this glob, e.g. 'hopper*' or '*/seed=0'; repeatable")
    p.add_argument("--finish-by", metavar="HH:MM",
                   help="until then, start only runs expected to end by then (from the sweep's finished runs), the "
                        "others after them (for a machine or allocation whose time ends; also YYYY-MM-DDTHH:MM)")
    p.set_defaults(func=cmd_sweep)
    p = sub.add_parser("report", help="tables and plots of a sweep (aggregated over seeds) or of run folders")
    p.add_argument("folders", nargs="+", metavar="FOLDER",
                   help="a sweep folder; one or more run folders of seqrl train / finetune (each its own setting, "
                        "a sweep's runs grouped by setting); or a folder of run folders, e.g. research/results/campaign/tokenization")
    p.add_argument("--output-dir", help="where report.md and the plots go (default: FOLDER/report; "
                                        "required for several run folders)")
    p.set_defaults(func=cmd_report)
    p = sub.add_parser("configs", help="the configs and sweep specs shipped in the package, by name")
    p.set_defaults(func=cmd_configs)


def main(argv: list[str] | None = None) -> int:
    return run_parser(build_parser(), argv)


def run_parser(parser: argparse.ArgumentParser, argv: list[str] | None = None) -> int:
    """Parse ``argv`` with ``parser`` (its subcommands set ``func``) and run the chosen command, as
    ``seqrl`` does: ``section.key=value`` overrides may follow the options, an unknown option ends
    with a guess, and a user's error is one line on stderr with exit status 2."""
    args, extra = parser.parse_known_args(argv)
    # `section.key=value` overrides may also come after the options
    if extra:
        if hasattr(args, "overrides") and all("=" in a and not a.startswith("-") for a in extra):
            args.overrides = list(args.overrides) + extra
        else:
            _unrecognized(parser, sys.argv[1:] if argv is None else argv, extra)
    try:
        return args.func(args)
    except BrokenPipeError:
        # output piped into `head` and the like: stop quietly
        sys.stderr.close()
        return 0
    except _user_errors() as exc:
        print(f"seqrl: error: {_error_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("seqrl: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
