"""The models' settings, apart from the models so that a config loads, and the CLI answers,
without importing torch: ``GPTConfig`` for the causal transformer (``seqrl.models.gpt``) and
``DTConfig`` for the Decision Transformer around it (``seqrl.models.decision_transformer``).
"""

from __future__ import annotations

from dataclasses import dataclass

ACTIVATION_NAMES = ("relu", "gelu", "gelu_new")  # seqrl.models.gpt.ACTIVATIONS makes each


@dataclass(frozen=True)
class GPTConfig:
    n_layer: int = 3
    n_head: int = 1
    n_embd: int = 128
    dropout: float = 0.1
    activation: str = "relu"  # the DT code uses ReLU; GPT-2 uses gelu_new
    mlp_ratio: int = 4  # inner MLP size = mlp_ratio * n_embd
    layer_norm_eps: float = 1e-5

    def __post_init__(self):
        for key in ("n_layer", "n_head", "n_embd", "mlp_ratio"):
            if getattr(self, key) < 1:
                raise ValueError(f"{key} must be >= 1, got {getattr(self, key)}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")
        if self.n_embd % self.n_head != 0:
            raise ValueError(f"n_head ({self.n_head}) must divide the embedding size ({self.n_embd})")
        if self.activation not in ACTIVATION_NAMES:
            raise ValueError(f"activation must be one of {list(ACTIVATION_NAMES)}, got '{self.activation}'")


ACTION_HEADS = ("deterministic", "tanh_gaussian", "categorical")
POSITION_EMBEDDINGS = ("none", "learned", "constant")
# "normal": every Linear and Embedding N(0, 0.02), biases 0 (minGPT, which the DT Atari code uses,
# and CORL's DT); "original": the DT gym code's (kzl/decision-transformer, gym/decision_transformer/
# models/decision_transformer.py): GPT-2's initialisation inside the transformer only, torch's
# defaults for the embeddings and heads, which leaves the timestep table at N(0, 1)
WEIGHT_INITS = ("normal", "original")


@dataclass(frozen=True)
class DTConfig:
    observation_shape: tuple[int, ...] = (11,)  # (S,) for vector states, (C, H, W) for frames
    act_dim: int = 3  # action dimensions, or the number of discrete actions
    embed_dim: int = 128
    n_layer: int = 3
    n_head: int = 1
    context_length: int = 20  # K timesteps
    dropout: float = 0.1
    activation: str = "relu"
    timestep_table_size: int = 1000  # rows of the timestep embedding: timesteps 0 .. timestep_table_size - 1
    # False: no timestep embedding at all, as the ODT code's model (facebookresearch/online-dt,
    # main.py's --ordering default 0, so decision_transformer.py adds no order embedding and its GPT-2
    # has no position embedding): the tokens carry no absolute time (docs/results/odt.md)
    timestep_embedding: bool = True
    token_order: str = "RSA"  # any permutation of R (return-to-go), S (state), A (action)
    information_integration: bool = False
    action_head: str = "deterministic"  # "deterministic" (DT), "tanh_gaussian" (ODT), "categorical" (Atari)
    predict_state: bool = False
    predict_return: bool = False
    # "constant" adds one learned vector to every token: what transformers' DecisionTransformerModel
    # does by passing position_ids of zeros to GPT-2 (kept so its checkpoints import exactly)
    position_embedding: str = "none"
    layer_norm_eps: float = 1e-5  # of the GPT blocks' LayerNorms (GPT-2's layer_norm_epsilon)
    # "normal" fits the data markedly faster than the DT gym code's "original" (docs/results/README.md,
    # "Why seqrl's DT learned less than a reference DT"): an N(0, 1) timestep table swamps the state
    # and return-to-go signal in the shared embedding LayerNorm
    weight_init: str = "normal"

    def __post_init__(self):
        object.__setattr__(self, "observation_shape", tuple(int(d) for d in self.observation_shape))
        if self.context_length < 1:
            raise ValueError(f"context_length must be >= 1, got {self.context_length}")
        if not self.observation_shape or min(self.observation_shape) < 1 or self.act_dim < 1:
            raise ValueError(f"observation_shape {self.observation_shape} and act_dim {self.act_dim} must be positive")
        for key in ("embed_dim", "n_layer", "n_head"):
            if getattr(self, key) < 1:
                raise ValueError(f"{key} must be >= 1, got {getattr(self, key)}")
        if not 0 < self.layer_norm_eps < float("inf"):  # (NaN fails it too)
            raise ValueError(f"layer_norm_eps must be > 0, got {self.layer_norm_eps}")
        if sorted(self.token_order) != ["A", "R", "S"]:
            raise ValueError(f"token_order must be a permutation of 'RSA', got '{self.token_order}'")
        if self.action_head not in ACTION_HEADS:
            raise ValueError(f"action_head must be one of {ACTION_HEADS}, got '{self.action_head}'")
        if self.position_embedding not in POSITION_EMBEDDINGS:
            raise ValueError(f"position_embedding must be one of {POSITION_EMBEDDINGS}, got '{self.position_embedding}'")
        if self.timestep_table_size < 1:
            raise ValueError(f"timestep_table_size must be >= 1, got {self.timestep_table_size}")
        if self.weight_init not in WEIGHT_INITS:
            raise ValueError(f"weight_init must be one of {WEIGHT_INITS}, got '{self.weight_init}'")
        self.gpt_config()  # validates heads vs. embedding size and the activation

    @property
    def discrete_actions(self) -> bool:
        return self.action_head == "categorical"

    @property
    def needs_begin_token(self) -> bool:
        return self.token_order[0] == "A"

    def gpt_config(self) -> GPTConfig:
        return GPTConfig(
            n_layer=self.n_layer,
            n_head=self.n_head,
            n_embd=self.embed_dim,
            dropout=self.dropout,
            activation=self.activation,
            layer_norm_eps=self.layer_norm_eps,
        )
