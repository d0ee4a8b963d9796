"""The tiny pipeline and its finished run folder, shared by the pipeline tests of this package, and the
benchmark scripts that read a finished folder, imported as modules."""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from types import ModuleType

import pytest

from tests.training.conftest import TINY
from vom_torchrl.opponent_models.config import OpponentModelConfig
from vom_torchrl.pipeline.config import PipelineConfig
from vom_torchrl.pipeline.run import run_pipeline
from vom_torchrl.training.config import TrainConfig


def tiny_pipeline(out: Path, **changes) -> PipelineConfig:
    train = TrainConfig(**{**TINY, "total_frames": 300, "checkpoint_every": 150, "frames_per_batch": 50,
                           "variant_settings": {"inference": {"warm_start_episodes": 4, "warm_start_updates": 2,
                                                                      "depth": 3, "width": 16}}})
    config = PipelineConfig(
        seeds=[0, 1], out=str(out), jobs=2, progress=False, dataset_episodes=8, train=train,
        opponent_model=OpponentModelConfig(steps=20, width=16, z_dim=4, log_every=10),
        arms=["random", "nom", "tom", "grover", "inference", "inference_ar"], identification_episodes=20,
        iicr_episodes=12,
    )
    return replace(config, **changes)


@pytest.fixture(scope="package")
def finished(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One pipeline run for every test of the package: it is the slowest fixture of the suite."""
    out = tmp_path_factory.mktemp("pipeline")
    run_pipeline(tiny_pipeline(out))
    return out


BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"


@pytest.fixture
def benchmark_script(monkeypatch: pytest.MonkeyPatch) -> Callable[[str], ModuleType]:
    """``benchmarks/NAME.py`` as a module, with ``benchmarks/`` on the path for ``benchmark_machine``."""
    monkeypatch.syspath_prepend(str(BENCHMARKS))

    def load(name: str) -> ModuleType:
        spec = importlib.util.spec_from_file_location(name, BENCHMARKS / f"{name}.py")
        script = importlib.util.module_from_spec(spec)
        monkeypatch.setitem(sys.modules, name, script)
        spec.loader.exec_module(script)
        return script

    return load
