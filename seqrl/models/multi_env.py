"""Decision Transformers of several environments on one transformer body.

Each environment keeps the layers its observations and actions size (``ENV_LAYERS``: the state
and action embeddings, the action head); everything else (the GPT, the embedding LayerNorm, the
timestep table, the return embedding) is one, shared. A batch holds windows of every
environment: each environment's windows are embedded by its own layers, the GPT runs on all of
them at once, and each window's actions are read by its environment's head.

``member(name)`` is that environment's ``DecisionTransformer`` built on the same parameters (not
copies): it evaluates in the environment, and saved alone it is a model folder like any other,
which ``seqrl eval`` plays and ``train.init_from`` takes over.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch
import torch.nn as nn

from seqrl.models.config import DTConfig
from seqrl.models.decision_transformer import ENV_LAYERS, DecisionTransformer, decay_groups


@dataclass(frozen=True)
class MultiEnvConfig:
    """One ``DTConfig`` per environment (by name, in batch order), equal but for the spaces."""

    members: dict[str, DTConfig]

    def __post_init__(self):
        if len(self.members) < 2:
            raise ValueError(f"a multi-environment model needs at least two environments, got {len(self.members)}")
        names = list(self.members)
        for name in names:
            if not name or "." in name:
                raise ValueError(f"environment name {name!r} must be non-empty and without '.'")
        body = [_body_settings(config) for config in self.members.values()]
        for name, settings in zip(names[1:], body[1:]):
            if settings != body[0]:
                key = next(k for k in settings if settings[k] != body[0][k])
                raise ValueError(f"the members' transformer bodies differ: {key} is {body[0][key]!r} for "
                                 f"{names[0]}, {settings[key]!r} for {name}")
        if self.first.discrete_actions or self.first.action_head != "deterministic":
            raise ValueError(f"a multi-environment model trains deterministic action heads (DT on MuJoCo), "
                             f"got '{self.first.action_head}'")
        if self.first.predict_state or self.first.predict_return:
            raise ValueError("a multi-environment model predicts actions only (model.predict_state and "
                             "model.predict_return must be false)")

    @property
    def first(self) -> DTConfig:
        return next(iter(self.members.values()))

    @property
    def context_length(self) -> int:
        return self.first.context_length


def _take_body(target: nn.Module, source: DecisionTransformer) -> None:
    """Point ``target``'s body modules and parameters at ``source``'s (shared, not copied)."""
    for key, module in source.named_children():
        if key not in ENV_LAYERS:
            setattr(target, key, module)
    for key, parameter in source.named_parameters(recurse=False):
        setattr(target, key, parameter)
    target.embed_timestep = source.embed_timestep  # None for a model without timestep embeddings (no child then)


def _body_settings(config: DTConfig) -> dict:
    settings = dataclasses.asdict(config)
    del settings["observation_shape"], settings["act_dim"]
    return settings


class MultiEnvDecisionTransformer(nn.Module):
    def __init__(self, config: MultiEnvConfig):
        super().__init__()
        self.config = config
        members = {name: DecisionTransformer(member) for name, member in config.members.items()}
        first = next(iter(members.values()))
        _take_body(self, first)  # the body: the first member's modules and parameters, registered here once
        self.env_layers = nn.ModuleDict()  # each environment's own layers
        for name, member in members.items():
            self.env_layers[name] = nn.ModuleDict({key: getattr(member, key) for key in ENV_LAYERS if hasattr(member, key)})
            if member is not first:
                _take_body(member, first)  # every member on the one body
        self._members = members  # a plain dict: the members are not submodules (their parameters are these)

    @property
    def names(self) -> list[str]:
        return list(self._members)

    def member_folders(self, model_folder) -> str:
        """Where a run saved its members, beside its whole model's ``model_folder``: what to name
        instead of the whole model where one environment's model is needed."""
        from pathlib import Path

        return ", ".join(str(Path(model_folder).parent / "models" / name) for name in self.names)

    def member(self, name: str) -> DecisionTransformer:
        """Environment ``name``'s Decision Transformer, on this model's parameters."""
        return self._members[name]

    def forward(
        self,
        states: dict[str, torch.Tensor],  # name -> (B_i, K, obs_i)
        actions: dict[str, torch.Tensor],  # name -> (B_i, K, act_i)
        returns_to_go: torch.Tensor,  # (B, K, 1), B = sum of B_i, the environments in ``names`` order
        timesteps: torch.Tensor,  # (B, K) long
        mask: torch.Tensor | None = None,  # (B, K) bool
    ) -> dict[str, torch.Tensor]:
        """Action predictions {name: (B_i, K, act_i)} for windows of several environments, in one
        GPT pass; the result is each member's own forward on its windows."""
        names = [name for name in self.names if name in states]
        sizes = [states[name].shape[0] for name in names]
        returns, times = returns_to_go.split(sizes), timesteps.split(sizes)
        x = torch.cat([self.member(name).embed_sequence(states[name], actions[name], r, t)
                       for name, r, t in zip(names, returns, times)])
        first = self.member(self.names[0])
        h, read = first.encode(x, timesteps.shape[1], mask)
        return {name: self.member(name).read_heads(part, read)["action"] for name, part in zip(names, h.split(sizes))}

    def parameter_groups(self, weight_decay: float) -> list[dict]:
        """As ``DecisionTransformer.parameter_groups``, over the body and every environment's layers."""
        return decay_groups(self, weight_decay)

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())
