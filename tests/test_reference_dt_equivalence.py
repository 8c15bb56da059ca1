"""seqrl's Decision Transformer computes what the reference DT of the learning-gap investigation
computes (benchmarks/learning_ablation.py, written to the description of CORL's DT): with the same
weights, the same windows give the same actions and the same gradients, whether the windows are
left-padded (seqrl's sampler, the DT code's) or right-padded with timesteps running on (CORL's).
So the learning gap is not in the model or the padding side."""

import pytest
import torch

from benchmarks.learning_ablation import (Arm, ReferenceDT, copy_reference_weights, masked_mse,
                                          reference_names, seqrl_model)

K, S, A = 20, 11, 3


def _windows(lengths, right_padded, generator):
    """B windows with ``lengths[i]`` real steps each, at episode timesteps 100 + (0..n-1)."""
    B = len(lengths)
    values = (torch.randn(B, K, S, generator=generator), torch.randn(B, K, A, generator=generator).tanh(),
              torch.randn(B, K, 1, generator=generator))
    states, actions, rtg = (torch.zeros_like(v) for v in values)
    timesteps, mask = torch.zeros(B, K, dtype=torch.long), torch.zeros(B, K, dtype=torch.bool)
    for i, n in enumerate(lengths):
        at = slice(0, n) if right_padded else slice(K - n, K)
        for out, value in zip((states, actions, rtg), values):
            out[i, at] = value[i, :n]
        mask[i, at] = True
        timesteps[i] = torch.arange(100, 100 + K) if right_padded else torch.arange(100 + n - K, 100 + n).clamp(min=0)
    return states, actions, rtg, timesteps, mask


@pytest.mark.parametrize("activation", ["relu", "gelu"])
def test_same_weights_same_actions_and_gradients_either_padding(activation):
    torch.manual_seed(0)
    reference = ReferenceDT(S, A, activation, qkv_init="xavier").eval()
    mine = seqrl_model(Arm("seqrl", activation=activation, weight_init="normal"), S, A).eval()
    copy_reference_weights(mine, reference)
    lengths = [K, 5, 1, 13]
    left = _windows(lengths, right_padded=False, generator=torch.Generator().manual_seed(1))
    right = _windows(lengths, right_padded=True, generator=torch.Generator().manual_seed(1))

    theirs, ours = reference(*right), mine(*left)["action"]
    for i, n in enumerate(lengths):  # the real steps, in order, from each side's slots
        torch.testing.assert_close(ours[i, K - n:], theirs[i, :n], rtol=0, atol=1e-6)

    masked_mse(theirs, right[1], right[4]).backward()
    masked_mse(ours, left[1], left[4]).backward()
    for name, theirs_name in reference_names(mine).items():
        p = mine.get_parameter(name)
        expected = reference.get_parameter(theirs_name).grad[: p.shape[0]]
        torch.testing.assert_close(p.grad, expected, rtol=1e-4, atol=1e-7, msg=name)


def test_every_parameter_is_mapped_once():
    reference = ReferenceDT(S, A, "relu")
    mine = seqrl_model(Arm("seqrl", weight_init="normal"), S, A)
    names = reference_names(mine)
    assert sorted(names.values()) == sorted(name for name, _ in reference.named_parameters())
    for name, theirs_name in names.items():
        ours, theirs = mine.get_parameter(name).shape, reference.get_parameter(theirs_name).shape
        rows = theirs[0] - K if name == "embed_timestep.weight" else theirs[0]  # right padding runs K steps on
        assert (rows, *theirs[1:]) == tuple(ours), name


def test_the_trainers_updates_are_the_reference_loops():
    """seqrl's Trainer (fused AdamW with weight decay on matrices, warm-up, clipping at 0.25, the
    last-block fast path) and the reference arms' loop (AdamW on every parameter, LambdaLR warm-up,
    every token through every block) move the same weights the same way on the same batches
    (dropout off, so no random stream differs). Decay on the other parameters changes them by
    lr * wd = 1e-7 a step, inside the tolerance."""
    import copy

    from seqrl.config import TrainConfig
    from seqrl.models.decision_transformer import DecisionTransformer, DTConfig
    from seqrl.training.trainer import Trainer

    torch.manual_seed(0)
    ours = DecisionTransformer(DTConfig(observation_shape=(S,), act_dim=A, embed_dim=32, n_layer=2, n_head=2,
                                        context_length=K, dropout=0.0))
    theirs, initial = copy.deepcopy(ours), copy.deepcopy(ours)
    steps, warmup = 12, 4
    trainer = Trainer(ours, TrainConfig(steps=steps, warmup_steps=warmup, learning_rate=1e-3, weight_decay=1e-4,
                                        grad_clip=0.25, device="cpu"), progress=False)
    optimizer = torch.optim.AdamW(theirs.parameters(), lr=1e-3, weight_decay=1e-4, betas=(0.9, 0.999))
    schedule = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda step: min((step + 1) / warmup, 1.0))
    generator = torch.Generator().manual_seed(2)
    for _ in range(steps):
        states, actions, rtg, timesteps, mask = _windows([K, 7, 1, 20, 13], right_padded=False, generator=generator)
        trainer.train_step({"states": states, "actions": actions, "returns_to_go": rtg, "timesteps": timesteps, "mask": mask})
        theirs.train()
        loss = masked_mse(theirs(states, actions, rtg, timesteps, mask, every_token=True)["action"], actions, mask)
        optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(theirs.parameters(), 0.25)
        optimizer.step()
        schedule.step()
    for (name, p), q in zip(ours.named_parameters(), theirs.parameters()):
        torch.testing.assert_close(p, q, rtol=0, atol=2e-6, msg=name)
    assert max((p - p0).abs().max().item() for p, p0 in zip(ours.parameters(), initial.parameters())) > 1e-3  # they moved
