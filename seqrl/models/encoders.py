"""State encoders: a linear embedding for vector states, the Nature CNN for stacked frames."""

from __future__ import annotations

import torch
import torch.nn as nn


class NatureCNN(nn.Module):
    """Mnih et al. (2015): 32/64/64 channels, kernels 8/4/3, strides 4/2/1, then a linear layer.

    Input (N, C, 84, 84) uint8 or float in [0, 255]; the DT Atari code scales by 1/255 and ends
    with tanh after the linear layer.
    """

    def __init__(self, in_channels: int, out_dim: int, frame_size: int = 84):
        super().__init__()
        self.conv = nn.Sequential(
            nn.Conv2d(in_channels, 32, kernel_size=8, stride=4),
            nn.ReLU(),
            nn.Conv2d(32, 64, kernel_size=4, stride=2),
            nn.ReLU(),
            nn.Conv2d(64, 64, kernel_size=3, stride=1),
            nn.ReLU(),
            nn.Flatten(),
        )
        with torch.no_grad():
            n_flat = self.conv(torch.zeros(1, in_channels, frame_size, frame_size)).shape[1]
        self.linear = nn.Sequential(nn.Linear(n_flat, out_dim), nn.Tanh())

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        # under autocast the convolutions run in bf16: cast the pixels once, straight to it (the
        # same values as fp32 x / 255 cast by autocast, without the two fp32 passes)
        device = frames.device.type
        dtype = torch.get_autocast_dtype(device) if torch.is_autocast_enabled(device) else torch.float32
        return self.linear(self.conv(frames.to(dtype) / 255.0))


def make_state_encoder(observation_shape: tuple[int, ...], out_dim: int) -> nn.Module:
    if len(observation_shape) == 1:
        return nn.Linear(observation_shape[0], out_dim)
    if len(observation_shape) == 3:
        return NatureCNN(observation_shape[0], out_dim, frame_size=observation_shape[-1])
    raise ValueError(f"observation shape {observation_shape} is neither a vector nor (C, H, W) frames")
