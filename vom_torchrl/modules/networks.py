"""Plain networks that the TensorDict modules wrap."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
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

    def __init__(self, in_features: int, out_features: int,
                 depth: int = THESIS_DEPTH, width: int = THESIS_WIDTH) -> None:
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
        #: where the linear layers sit in ``net`` (their parameters' keys: ``net.INDEX.weight``)
        self.linear_keys = [str(i) for i, layer in enumerate(self.net) if isinstance(layer, nn.Linear)]

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        return self.net(self._concat(inputs))

    def forward_stacked(self, params: TensorDictBase, *inputs: torch.Tensor) -> torch.Tensor:
        """The network under K parameter sets at once, on inputs shared by all of them.

        ``params`` holds this module's parameters stacked along a leading dimension of size K, as
        a loss's ``convert_to_functional`` copies are (TD3's twin critics). One ``baddbmm`` per
        layer gives what ``vmap`` over K functional copies gives, without swapping parameters into
        the module and out again, which cost more than the maths at the thesis's sizes. Returns
        ``[K, *batch, out_features]``; the gradient reaches the stacked parameters.
        """
        x = self._concat(inputs)
        batch = x.shape[:-1]
        h = x.reshape(1, -1, x.shape[-1])
        last = len(self.linear_keys) - 1
        for i, key in enumerate(self.linear_keys):
            weight, bias = params.get(("net", key, "weight")), params.get(("net", key, "bias"))
            h = torch.baddbmm(bias.unsqueeze(-2), h.expand(weight.shape[0], *h.shape[1:]), weight.transpose(-1, -2))
            if i < last:
                h = h.relu()
        return h.reshape(h.shape[0], *batch, h.shape[-1])

    def _concat(self, inputs: tuple[torch.Tensor, ...]) -> torch.Tensor:
        x = torch.cat(inputs, dim=-1)
        if x.shape[-1] != self.in_features:
            widths = " + ".join(str(t.shape[-1]) for t in inputs)
            raise VomError(f"network expects {self.in_features} input features, got {widths} = {x.shape[-1]}")
        return x
