"""The Decision Transformer (Chen et al. 2021): returns-to-go, states and actions as one token
sequence for a causal GPT, which predicts each action from the tokens before it.

Token layout for the default order "RSA", K timesteps::

    R_0 s_0 a_0 R_1 s_1 a_1 ... R_{K-1} s_{K-1} a_{K-1}        (B, 3K, C)

Every embedding gets the learned embedding of its episode timestep added (unless
``timestep_embedding`` is off, as in the ODT code), then one LayerNorm.
Predictions are read from hidden states so that no target is ever visible to its own prediction:

* the action a_t from the token right before a_t (s_t for "RSA", as in the original code); when the
  order starts with the action, a learned begin-of-sequence token is prepended so that a_0 has a
  token before it;
* the next state s_{t+1} and return-to-go R_{t+1} from the last token of timestep t (a_t for
  "RSA", as in the original), or, with ``information_integration``, from the sum of the state and
  action tokens of timestep t (so that the state token's information reaches the prediction
  directly, not only through the action token's attention).
"""

from __future__ import annotations

import torch
import torch.nn as nn

from seqrl.models.encoders import make_state_encoder
from seqrl.models.config import DTConfig
from seqrl.models.gpt import GPT
from seqrl.models.heads import CategoricalHead, DeterministicHead, TanhGaussianHead

# the modules sized by the environment's observations and actions; every other one (the GPT, the
# embedding LayerNorm, the timestep table, the return embedding and head) is the transformer body,
# which a model of another MuJoCo task can take over (seqrl.training.transfer)
ENV_LAYERS = ("embed_state", "embed_action", "action_head", "state_head")


class DecisionTransformer(nn.Module):
    def __init__(self, config: DTConfig):
        super().__init__()
        self.config = config
        C = config.embed_dim
        self.embed_timestep = nn.Embedding(config.timestep_table_size, C) if config.timestep_embedding else None
        self.embed_return = nn.Linear(1, C)
        self.embed_state = make_state_encoder(config.observation_shape, C)
        if config.discrete_actions:
            self.embed_action = nn.Sequential(nn.Embedding(config.act_dim, C), nn.Tanh())
        else:
            self.embed_action = nn.Linear(config.act_dim, C)
        self.embed_ln = nn.LayerNorm(C)
        n_tokens = 3 * config.context_length + int(config.needs_begin_token)
        if config.position_embedding == "learned":
            self.position = nn.Parameter(torch.zeros(1, n_tokens, C))
        elif config.position_embedding == "constant":
            self.position = nn.Parameter(torch.zeros(1, 1, C))
        if config.needs_begin_token:
            self.begin_token = nn.Parameter(torch.zeros(1, 1, C))
        self.gpt = GPT(config.gpt_config())

        state_dim = config.observation_shape[0] if len(config.observation_shape) == 1 else None
        if config.action_head == "deterministic":
            self.action_head = DeterministicHead(C, config.act_dim, tanh=True)
        elif config.action_head == "tanh_gaussian":
            self.action_head = TanhGaussianHead(C, config.act_dim)
        else:
            self.action_head = CategoricalHead(C, config.act_dim)
        if config.predict_state:
            if state_dim is None:
                raise ValueError("predict_state needs vector observations")
            self.state_head = nn.Linear(C, state_dim)
        if config.predict_return:
            self.return_head = nn.Linear(C, 1)

        if config.weight_init == "normal":
            self.apply(_init_normal)

        # where each modality sits inside a timestep's block of three tokens
        self._slot = {m: config.token_order.index(m) for m in "RSA"}
        self._read_plans: dict = {}  # (K, heads, device) -> what _reads returns

    # -- the token sequence ---------------------------------------------------------------------
    def embed_states(self, states: torch.Tensor) -> torch.Tensor:
        """State embeddings (B, K, C) of states (B, K, *obs_shape), before the timestep embedding."""
        B, K = states.shape[:2]
        return self.embed_state(states.reshape(B * K, *states.shape[2:])).reshape(B, K, -1)

    def embed_tokens(self, modality: str, values: torch.Tensor, timesteps: torch.Tensor) -> torch.Tensor:
        """The tokens (B, K, C) of one modality, "R" (returns-to-go (B, K, 1)), "S" (states) or "A"
        (actions), with their timestep embedding and the embedding LayerNorm: each token depends on
        its own value and timestep only, so an evaluator may keep them from step to step."""
        return self.embed_ln(self._token_inputs(modality, values, self._time(timesteps)))

    def _time(self, timesteps: torch.Tensor) -> torch.Tensor | None:
        """The timestep embeddings (B, K, C); None for a model without them."""
        return None if self.embed_timestep is None else self.embed_timestep(timesteps)

    def _token_inputs(self, modality: str, values: torch.Tensor, time: torch.Tensor | None) -> torch.Tensor:
        dtype = self.embed_ln.weight.dtype
        if modality == "S":
            x = self.embed_states(values)
        elif modality == "A":
            x = self.embed_action(values if self.config.discrete_actions else values.to(dtype))
        else:
            x = self.embed_return(values.to(dtype))
        return x if time is None else x + time

    def sequence(self, tokens: torch.Tensor) -> torch.Tensor:
        """The GPT's input (B, T, C) from the tokens (B, K, 3, C) of K timesteps in token order."""
        B, K = tokens.shape[:2]
        x = tokens.reshape(B, 3 * K, -1)  # (B, 3K, C)
        if self.config.needs_begin_token:
            x = torch.cat([self.embed_ln(self.begin_token).expand(B, 1, -1), x], dim=1)  # (B, 1 + 3K, C)
        if self.config.position_embedding == "learned":
            x = x + self.position[:, : x.shape[1]]
        elif self.config.position_embedding == "constant":
            x = x + self.position
        return x

    def embed_sequence(self, states, actions, returns_to_go, timesteps) -> torch.Tensor:
        """The GPT's input (B, T, C) of a window: ``embed_tokens`` of all three modalities (one
        timestep lookup, one LayerNorm), in token order."""
        time = self._time(timesteps)  # (B, K, C)
        values = {"R": returns_to_go, "S": states, "A": actions}
        tokens = torch.stack([self._token_inputs(m, values[m], time) for m in self.config.token_order], dim=2)
        return self.sequence(self.embed_ln(tokens))  # (B, K, 3, C), then flat

    def _token_mask(self, mask: torch.Tensor | None) -> torch.Tensor | None:
        if mask is None or bool(mask.all()):
            return None  # no padding: the fused causal kernel is exact
        token_mask = mask.repeat_interleave(3, dim=1)  # (B, 3K)
        if self.config.needs_begin_token:
            token_mask = torch.cat([torch.ones_like(token_mask[:, :1]), token_mask], dim=1)
        return token_mask

    def _positions(self, K: int, device) -> dict[str, torch.Tensor]:
        """Flat token positions (K,) that each prediction is read from."""
        offset = int(self.config.needs_begin_token)
        block = offset + 3 * torch.arange(K, device=device)
        return {
            "action": block + self._slot["A"] - 1,
            "last": block + 2,
            "state": block + self._slot["S"],
            "action_token": block + self._slot["A"],
        }

    def _reads(self, K: int, heads: tuple[str, ...], device) -> tuple[torch.Tensor | None, dict, int]:
        """The token positions (P,) that ``heads`` read from, sorted (None: every token); where each
        prediction's K tokens sit among them (a slice, a view, where they are evenly spaced); and
        how many leading tokens are needed at all (attention is causal: none after the last read)."""
        key = (K, heads, str(device))
        if key not in self._read_plans:
            offset = int(self.config.needs_begin_token)
            names = ["action"] if "action" in heads else []
            if "state" in heads or "return" in heads:
                names += ["state", "action_token"] if self.config.information_integration else ["last"]
            positions = self._positions(K, "cpu")
            tokens = {name: positions[name].tolist() for name in names}
            union = sorted(set().union(*tokens.values()))
            index = {p: i for i, p in enumerate(union)}
            read = {}
            for name, positions in tokens.items():
                at = [index[p] for p in positions]
                step = at[1] - at[0] if K > 1 else 1
                evenly = at == list(range(at[0], at[0] + step * K, step))
                read[name] = slice(at[0], at[0] + step * (K - 1) + 1, step) if evenly else torch.tensor(at, device=device)
            every_token = len(union) in (0, 3 * K + offset)
            query = None if every_token else torch.tensor(union, device=device)
            self._read_plans[key] = (query, read, 3 * K + offset if every_token else union[-1] + 1)
        return self._read_plans[key]

    # -- predictions ----------------------------------------------------------------------------
    def forward(
        self,
        states: torch.Tensor,  # (B, K, *obs_shape)
        actions: torch.Tensor,  # (B, K, A) float, or (B, K) long for discrete actions
        returns_to_go: torch.Tensor,  # (B, K, 1)
        timesteps: torch.Tensor,  # (B, K) long
        mask: torch.Tensor | None = None,  # (B, K) bool, False at padding
        heads: tuple[str, ...] = ("action",),
        every_token: bool = False,
    ) -> dict[str, torch.Tensor]:
        """Predictions for every timestep of the window: ``action`` (head parameters for a_t),
        ``state`` (s_{t+1}) and ``return`` (R_{t+1}) for the heads asked for.

        The last GPT block runs its queries and MLP only at the tokens these heads read (K of the
        3K for the action alone), and tokens after the last of them are dropped; the result is the
        full forward's at those tokens.
        ``every_token=True`` runs every token through every block instead, as the DT code does.
        """
        x = self.embed_sequence(states, actions, returns_to_go, timesteps)
        h, read = self.encode(x, timesteps.shape[1], mask, heads, every_token)
        return self.read_heads(h, read, heads)

    def encode(self, x: torch.Tensor, K: int, mask: torch.Tensor | None = None, heads: tuple[str, ...] = ("action",),
               every_token: bool = False) -> tuple[torch.Tensor, dict]:
        """The GPT's hidden states (B, P, C) at the tokens ``heads`` read, of the sequence ``x``
        (B, T, C) of K timesteps that ``sequence`` made, and where each head's K tokens sit among them."""
        token_mask = self._token_mask(mask)
        if every_token:
            query, read = None, self._positions(K, x.device)
        else:
            query, read, length = self._reads(K, tuple(heads), x.device)
            x = x[:, :length]
            token_mask = None if token_mask is None else token_mask[:, :length]
        return self.gpt(x, token_mask, query_positions=query), read  # (B, P, C): the tokens read

    def read_heads(self, h: torch.Tensor, read: dict, heads: tuple[str, ...] = ("action",)) -> dict[str, torch.Tensor]:
        """The predictions of ``heads`` from the hidden states ``encode`` gave."""
        out = {}
        if "action" in heads:
            out["action"] = self.action_head(h[:, read["action"]])
        if "state" in heads or "return" in heads:
            if self.config.information_integration:
                summary = h[:, read["state"]] + h[:, read["action_token"]]
            else:
                summary = h[:, read["last"]]
            if "state" in heads:
                out["state"] = self.state_head(summary)
            if "return" in heads:
                out["return"] = self.return_head(summary)
        return out

    @torch.no_grad()
    def predict_last_action(self, states, actions, returns_to_go, timesteps, mask=None, tokens=None):
        """Head parameters for the action of the last timestep only: (B, A) (or a tuple of them).

        Equal to ``forward(...)["action"][:, -1]``, with less work: attention is causal, so the
        tokens after the one the action is read from change nothing and are dropped, and the last
        GPT block runs its query, MLP and head for that one token only. ``tokens`` (B, K, 3, C),
        made by ``embed_tokens``, may stand in for the window's inputs (states, actions and
        returns-to-go then None; the tokens after the last action's query may hold anything).
        """
        x = self.embed_sequence(states, actions, returns_to_go, timesteps) if tokens is None else self.sequence(tokens)
        token_mask = self._token_mask(mask)
        K = timesteps.shape[1] if tokens is None else tokens.shape[1]
        last = int(self._positions(K, x.device)["action"][-1])
        x = x[:, : last + 1]  # (B, last + 1, C)
        if token_mask is not None:
            token_mask = token_mask[:, : last + 1]
        query = torch.tensor([last], device=x.device)
        h = self.gpt(x, token_mask, query_positions=query)  # (B, 1, C)
        return self.action_head(h[:, 0])

    def act(self, head_params, deterministic: bool = True, generator: torch.Generator | None = None):
        if isinstance(self.action_head, DeterministicHead):
            return head_params
        return self.action_head.act(head_params, deterministic=deterministic, generator=generator)

    # -- optimisation ---------------------------------------------------------------------------
    def parameter_groups(self, weight_decay: float) -> list[dict]:
        return decay_groups(self, weight_decay)

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())


def decay_groups(model: nn.Module, weight_decay: float) -> list[dict]:
    """The optimiser's parameter groups: weight decay on matrices only (not biases, LayerNorm
    gains or embeddings' positions)."""
    decay, no_decay = [], []
    for name, p in model.named_parameters():
        (decay if p.dim() >= 2 and not name.endswith(("position", "begin_token")) else no_decay).append(p)
    return [
        {"params": decay, "weight_decay": weight_decay},
        {"params": no_decay, "weight_decay": 0.0},
    ]


def _init_normal(module: nn.Module) -> None:
    # the convolutions of the Atari encoder keep torch's defaults, as in the DT Atari code
    if isinstance(module, (nn.Linear, nn.Embedding)):
        nn.init.normal_(module.weight, mean=0.0, std=0.02)
        if isinstance(module, nn.Linear) and module.bias is not None:
            nn.init.zeros_(module.bias)
