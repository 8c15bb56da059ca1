"""CORL's Decision Transformer weights as a seqrl model, so that seqrl's evaluator plays CORL's
checkpoints exactly as it plays its own.

CORL's ``DecisionTransformer`` (``algorithms/offline/dt.py``) and seqrl's with
``model.activation=gelu`` compute the same function (``tests/research/test_corl_model.py`` checks
it against CORL's own class): the same embeddings, LayerNorms, attention (CORL's
``nn.MultiheadAttention`` holds q, k and v in one ``in_proj`` matrix, in seqrl's ``qkv`` order), MLP,
final LayerNorm and tanh head at the state tokens. CORL's timestep table has ``episode_len + K``
rows (the padding's timesteps run past the episode's end); the seqrl model gets all of them.

    python research/conditioning/corl_model.py /work/conditioning/kept/hopper-medium-v5/seed=0 OUT --dataset hopper-medium-v5

writes ``OUT/step_XXXXXXXX/`` (a seqrl model folder) for every kept CORL checkpoint, with the
state statistics CORL computes (from the HDF5 export, std + 1e-6, as seqrl's), returns / 1000,
and the evaluation settings of the comparison (20 episodes per target, the paper targets), so
that ``dense_eval.py`` and ``seqrl eval`` play them.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent.parent))  # run as a file: the repository's root

EPISODE_LEN = 1000  # CORL's TrainConfig.episode_len


def seqrl_names(n_layer: int) -> dict[str, str]:
    """CORL's state-dict name -> seqrl's, for a model of ``n_layer`` blocks."""
    names = {
        "timestep_emb.weight": "embed_timestep.weight",
        "emb_norm.weight": "embed_ln.weight", "emb_norm.bias": "embed_ln.bias",
        "out_norm.weight": "gpt.ln_f.weight", "out_norm.bias": "gpt.ln_f.bias",
        "action_head.0.weight": "action_head.linear.weight", "action_head.0.bias": "action_head.linear.bias",
    }
    for corl, mine in (("state_emb", "embed_state"), ("action_emb", "embed_action"), ("return_emb", "embed_return")):
        names.update({f"{corl}.weight": f"{mine}.weight", f"{corl}.bias": f"{mine}.bias"})
    for i in range(n_layer):
        # nn.MultiheadAttention names its fused q/k/v projection in_proj_weight and in_proj_bias
        block = {"norm1.": "ln_1", "norm2.": "ln_2", "attention.in_proj_": "attn.qkv", "attention.out_proj.": "attn.proj",
                 "mlp.0.": "mlp.fc", "mlp.2.": "mlp.proj"}
        for corl, mine in block.items():
            for part in ("weight", "bias"):
                names[f"blocks.{i}.{corl}{part}"] = f"gpt.blocks.{i}.{mine}.{part}"
    return names


def seqrl_model(corl_state: dict, n_head: int, context_length: int, dropout: float = 0.1):
    """A seqrl ``DecisionTransformer`` holding CORL's weights ``corl_state`` (its model's state dict;
    its blocks' ``causal_mask`` buffers, made from K, are left out)."""
    from seqrl.models.decision_transformer import DecisionTransformer, DTConfig

    corl_state = {k: v for k, v in corl_state.items() if not k.endswith(".causal_mask")}
    n_layer = len({name.split(".")[1] for name in corl_state if name.startswith("blocks.")})
    state_dim = corl_state["state_emb.weight"].shape[1]
    act_dim = corl_state["action_emb.weight"].shape[1]
    table, embed = corl_state["timestep_emb.weight"].shape
    config = DTConfig(observation_shape=(state_dim,), act_dim=act_dim, embed_dim=embed, n_layer=n_layer, n_head=n_head,
                      context_length=context_length, dropout=dropout, activation="gelu", timestep_table_size=table)
    model = DecisionTransformer(config)
    names = seqrl_names(n_layer)
    unmapped = sorted(set(corl_state) - set(names))
    if unmapped:
        raise ValueError(f"CORL tensor '{unmapped[0]}' has no place in seqrl's model")
    model.load_state_dict({names[k]: v for k, v in corl_state.items()}, strict=True)
    return model


def convert_kept(kept: Path, out: Path, dataset: str, n_head: int = 1, context_length: int = 20) -> list[Path]:
    """Every ``kept/step_*/`` CORL checkpoint as a seqrl model folder ``out/step_XXXXXXXX/``."""
    from safetensors.torch import load_file

    from research.conditioning.corl_dt import default_root, dataset_stem, read_d4rl_arrays
    from seqrl.config import load_config
    from seqrl.data.transforms import state_statistics
    from seqrl.envs import scores
    from seqrl.training.checkpoint import save_model

    hdf5 = default_root() / "data" / f"{dataset_stem(dataset)}.hdf5"
    observations = read_d4rl_arrays(hdf5)["observations"].astype(np.float32)
    mean, std = state_statistics(observations)
    experiment = load_config(None, [f"data.dataset={dataset}", "eval.episodes=20", "train.precision=fp32"]).to_dict()
    env_id = scores.gym_env_id(dataset.split("-")[0], 5)
    written = []
    for folder in sorted(kept.glob("step_*")):
        step = int(folder.name.split("_")[1])
        tensors = load_file(str(folder / "tensors.safetensors"))
        model = seqrl_model({k[len("model."):]: v for k, v in tensors.items() if k.startswith("model.")}, n_head,
                            context_length)
        info = {"env_id": env_id, "dataset": dataset, "return_scale": 1000.0, "state_mean": mean, "state_std": std,
                "experiment": experiment, "converted_from": str(folder)}
        written.append(save_model(out / f"step_{step:08d}", model, info))
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("kept", type=Path, help="a run's kept checkpoints (keep_checkpoints.sh's kept/<dataset>/seed=N)")
    parser.add_argument("out", type=Path)
    parser.add_argument("--dataset", required=True)
    args = parser.parse_args(argv)
    for path in convert_kept(args.kept, args.out, args.dataset):
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
