"""The one Gaussian KL of the package: the VAE's (eq. 4.2, to ``N(0, I)``) and the inference
network's (eq. 4.11, to the embedding's distribution) are this function with different ``p``."""

from __future__ import annotations

import torch


def gaussian_kl(loc_q: torch.Tensor, scale_q: torch.Tensor, loc_p: torch.Tensor, scale_p: torch.Tensor) -> torch.Tensor:
    """``KL(N(loc_q, scale_q) || N(loc_p, scale_p))`` of diagonal Gaussians, summed over the last dimension.

    Written as ``0.5 * ((var_q + (loc_q - loc_p)^2) / var_p - 1 - 2 log(scale_q / scale_p))`` so that
    ``p = N(0, I)`` gives bit for bit the numbers of ``0.5 * (loc^2 + scale^2 - 1 - 2 log scale)``,
    the VAE's earlier closed form: seeded opponent models train as they did.

    Examples:
        >>> loc, scale = torch.tensor([[1.0, 0.0]]), torch.tensor([[1.0, 2.0]])
        >>> gaussian_kl(loc, scale, torch.zeros_like(loc), torch.ones_like(scale))  # 0.5 + (1.5 - log 2)
        tensor([1.3069])
    """
    return 0.5 * ((scale_q.pow(2) + (loc_q - loc_p).pow(2)) / scale_p.pow(2) - 1
                  - 2 * (scale_q.log() - scale_p.log())).sum(-1)
