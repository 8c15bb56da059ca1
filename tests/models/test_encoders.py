"""The Nature CNN's pixel scaling: one cast straight to the autocast dtype, the same values."""

import torch

from seqrl.models.encoders import NatureCNN


def reference(cnn: NatureCNN, frames: torch.Tensor) -> torch.Tensor:
    return cnn.linear(cnn.conv(frames.float() / 255.0))  # scale in fp32; autocast casts for the convs


def test_scaling_matches_the_fp32_path_with_and_without_autocast():
    torch.manual_seed(0)
    cnn = NatureCNN(4, 16)
    frames = torch.randint(0, 256, (3, 4, 84, 84), dtype=torch.uint8)
    assert torch.equal(cnn(frames), reference(cnn, frames))
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = cnn(frames)
        assert out.dtype == torch.bfloat16 and torch.equal(out, reference(cnn, frames))
