"""Each private TorchRL/torch API of ``vom_torchrl/_compat.py`` still does what the project relies
on: a TorchRL or torch upgrade that changes one fails here, by name, before any loss goes wrong."""

from __future__ import annotations

import torch
import torchrl
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.objectives import LossModule, SoftUpdate

from vom_torchrl import _compat


class _TwoNetworks(LossModule):
    """A loss with a delayed network, as TD3's, to soft-update."""

    def __init__(self) -> None:
        super().__init__()
        network = TensorDictModule(torch.nn.Linear(2, 1), in_keys=["x"], out_keys=["y"])
        self.convert_to_functional(network, "value_network", create_target_params=True)

    def forward(self, tensordict):
        return tensordict


def test_the_versions_it_was_checked_against_are_the_installed_ones() -> None:
    assert torchrl.__version__.startswith(_compat.CHECKED_AGAINST["torchrl"])
    assert torch.__version__.startswith(_compat.CHECKED_AGAINST["torch"])


def test_soft_update_pairs_are_each_network_and_its_target() -> None:
    loss = _TwoNetworks()
    updater = SoftUpdate(loss, tau=0.5)
    updater.init_()
    pairs = list(_compat.soft_update_pairs(updater))
    assert len(pairs) == 1
    source, target = pairs[0]
    assert sorted(source.keys(True, True)) == sorted(target.keys(True, True))
    assert source is not target


def test_foreach_lerp_moves_every_target_towards_its_source() -> None:
    targets, sources = [torch.zeros(3), torch.ones(2)], [torch.ones(3), torch.full((2,), 3.0)]
    _compat.foreach_lerp_(targets, sources, 0.25)
    torch.testing.assert_close(targets[0], torch.full((3,), 0.25))
    torch.testing.assert_close(targets[1], torch.full((2,), 1.5))


def test_vmap_func_runs_a_module_under_stacked_parameters() -> None:
    network = TensorDictModule(torch.nn.Linear(2, 1), in_keys=["x"], out_keys=["y"])
    params = TensorDict.from_module(network).expand(3).clone()
    out = _compat.vmap_func(network, (None, 0), randomness="error")(TensorDict({"x": torch.ones(4, 2)}, [4]), params)
    assert out["y"].shape == (3, 4, 1)


def test_cache_values_computes_a_property_once_and_clear_weakrefs_runs() -> None:
    calls = []

    class Cached(_TwoNetworks):
        @property
        @_compat.cache_values
        def doubled(self):
            calls.append(1)
            return 2

    loss = Cached()
    assert loss.doubled == 2 and loss.doubled == 2
    assert len(calls) == 1
    _compat.clear_weakrefs(loss, TensorDict(), "value_network_params")
