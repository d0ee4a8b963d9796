"""The examples in ``vom_torchrl.objectives``' docstrings run, and every exported loss has one.

The README's ``pytest -q`` collects ``tests/`` only (no ``--doctest-modules``), so the examples run
here, module by module, with the global RNG left as it was for the tests after them.
"""

from __future__ import annotations

import doctest
import importlib
import pkgutil
from types import ModuleType

import pytest
import torch

from vom_torchrl import objectives

MODULES = [importlib.import_module(f"{objectives.__name__}.{info.name}")
           for info in pkgutil.iter_modules(objectives.__path__)]


@pytest.mark.parametrize("module", MODULES, ids=lambda m: m.__name__.rsplit(".", 1)[-1])
def test_docstring_examples_run(module: ModuleType) -> None:
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    report: list[str] = []
    with torch.random.fork_rng():
        for test in doctest.DocTestFinder().find(module):
            runner.run(test, out=report.append)
    assert runner.failures == 0, "".join(report)


@pytest.mark.parametrize("name", objectives.__all__)
def test_every_exported_loss_has_an_example(name: str) -> None:
    assert doctest.DocTestParser().get_examples(getattr(objectives, name).__doc__ or ""), name
