"""vom-torchrl: variational opponent modelling as modular TorchRL components."""

from __future__ import annotations

__version__ = "0.2.0"
