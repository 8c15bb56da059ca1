"""seqrl: reinforcement learning as sequence modeling.

The public API (imported lazily, so that ``import seqrl`` and ``seqrl --help`` stay fast)::

    dataset = seqrl.load_dataset("hopper-medium-v5")
    config = seqrl.load_config("dt/hopper-medium", ["train.steps=1000"])
    result = seqrl.train(config)                      # == seqrl train CONFIG train.steps=1000
    report = seqrl.evaluate_checkpoint(result.run_dir, episodes=100)   # == seqrl eval RUN_DIR
    report = seqrl.evaluate_checkpoint(result.run_dir, video_dir="videos")   # == ... --video videos (GIFs)
    policy = seqrl.load_policy(result.run_dir)        # act in plain Python, one env
"""

from seqrl._version import __version__

_EXPORTS = {
    "ExperimentConfig": "seqrl.config",
    "DataConfig": "seqrl.config",
    "TrainConfig": "seqrl.config",
    "EvalConfig": "seqrl.config",
    "load_config": "seqrl.config",
    "FinetuneConfig": "seqrl.config",
    "OnlineConfig": "seqrl.config",
    "load_finetune_config": "seqrl.config",
    "DTConfig": "seqrl.models.config",
    "DecisionTransformer": "seqrl.models.decision_transformer",
    "GPTConfig": "seqrl.models.config",
    "GPT": "seqrl.models.gpt",
    "TrajectoryDataset": "seqrl.data.dataset",
    "load_dataset": "seqrl.setup",
    "write_minari": "seqrl.data.formats",
    "write_d4rl_hdf5": "seqrl.data.formats",
    "SamplerConfig": "seqrl.data.sampling",
    "WindowSampler": "seqrl.data.sampling",
    "Trainer": "seqrl.training.trainer",
    "DTObjective": "seqrl.training.losses",
    "load_model": "seqrl.training.checkpoint",
    "save_model": "seqrl.training.checkpoint",
    "DTAgent": "seqrl.evaluation.agent",
    "evaluate": "seqrl.evaluation.rollout",
    "train": "seqrl.api",
    "build": "seqrl.api",
    "evaluate_checkpoint": "seqrl.api",
    "load_policy": "seqrl.policy",
    "finetune": "seqrl.online.finetune",
    "normalized_score": "seqrl.envs.scores",
    "run_sweep": "seqrl.experiments",
    "make_report": "seqrl.experiments",
    "import_hf_checkpoint": "seqrl.interop",
    "export_hf_checkpoint": "seqrl.interop",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str):
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'seqrl' has no attribute '{name}'")
