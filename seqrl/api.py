"""The public API in one module; each function is one CLI subcommand.

>>> # result = seqrl.train(seqrl.load_config("dt/hopper-medium"))
>>> # report = seqrl.evaluate_checkpoint(result.run_dir / "model", episodes=100)

Nothing is defined here: the functions live where the layers put them (``seqrl.setup`` assembles
a run, ``seqrl.offline`` trains and evaluates, ``seqrl.online`` finetunes), and this module
gathers them for code that imports ``seqrl.api``.
"""

from seqrl.evaluation.rollout import load_eval_result
from seqrl.offline import (QUICKSTART_DATASET, QUICKSTART_OVERRIDES, TrainResult, check_eval_options,
                           env_kwargs_for_model, eval_settings, evaluate_checkpoint, quickstart, train)
from seqrl.setup import (RunSetup, announce_run, assemble, batch_memory_bytes, build, check_batch_memory,
                         check_env_matches, check_eval_context, check_run_folder, dataset_env_kwargs, default_run_dir,
                         infer_env_id, keep_top_episodes, load_dataset, machine_memory_bytes, make_agent, make_sampler,
                         objective_for, observation_source, resume_step, return_scale_for, target_returns_for)

Setup = RunSetup  # the name this class had here

__all__ = [
    "QUICKSTART_DATASET", "QUICKSTART_OVERRIDES", "RunSetup", "Setup", "TrainResult", "announce_run", "assemble",
    "batch_memory_bytes", "build", "check_batch_memory", "check_env_matches", "check_eval_context",
    "check_eval_options", "check_run_folder", "dataset_env_kwargs", "default_run_dir", "env_kwargs_for_model",
    "eval_settings", "evaluate_checkpoint", "infer_env_id", "keep_top_episodes", "load_dataset", "load_eval_result",
    "machine_memory_bytes", "make_agent", "make_sampler", "objective_for", "observation_source", "quickstart",
    "resume_step", "return_scale_for", "target_returns_for", "train",
]
