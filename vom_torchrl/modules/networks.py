"""Plain networks that the TensorDict modules wrap."""

from __future__ import annotations

import torch
from torch import nn

from vom_torchrl.errors import VomError

#: Thesis table 5.2: 4 layers of 200 units with ReLU for actor, critics and inference net.
THESIS_DEPTH = 4
THESIS_WIDTH = 200


class ConcatMLP(nn.Module):
    """An MLP over the concatenation of its inputs along the last dimension.

    ``depth`` counts linear layers (``depth - 1`` hidden layers of ``width`` units, then the output
    layer), which is how the thesis counts them.
    """

    def __init__(self, in_features: int, out_features: int, depth: int = THESIS_DEPTH, width: int = THESIS_WIDTH) -> None:
        super().__init__()
        if depth < 1:
            raise ValueError(f"an MLP needs at least one layer, got depth={depth}")
        sizes = [in_features] + [width] * (depth - 1)
        layers: list[nn.Module] = []
        for a, b in zip(sizes[:-1], sizes[1:]):
            layers += [nn.Linear(a, b), nn.ReLU()]
        layers.append(nn.Linear(sizes[-1], out_features))
        self.net = nn.Sequential(*layers)
        self.in_features = in_features

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        x = torch.cat(inputs, dim=-1)
        if x.shape[-1] != self.in_features:
            widths = " + ".join(str(t.shape[-1]) for t in inputs)
            raise VomError(f"network expects {self.in_features} input features, got {widths} = {x.shape[-1]}")
        return self.net(x)
