"""One local Ray instance for the package (starting one takes seconds), and the tiny pipeline recipe
the executor and sweep tests run on every engine."""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from tests.pipeline.conftest import tiny_pipeline


@pytest.fixture(scope="package")
def ray_cluster() -> Iterator[None]:
    """``ray.init(num_cpus=2)``: a local cluster, its workers on this interpreter's import path and
    at normal priority (Ray's nice 15 would starve them beside any other load)."""
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, _system_config={"worker_niceness": 0},
             runtime_env={"env_vars": {"PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}})
    yield
    ray.shutdown()


@pytest.fixture
def engine(request: pytest.FixtureRequest) -> str:
    """The executor a test is parametrized with (``indirect``); ``ray`` brings the package's cluster up."""
    if request.param == "ray":
        request.getfixturevalue("ray_cluster")
    return request.param


def tiny_recipe(folder: Path, **changes) -> Path:
    """The tiny pipeline (tests/pipeline/conftest.py) as a recipe file: NOM and TOM, one seed."""
    config = tiny_pipeline(folder / "unused", arms=["nom", "tom"], seeds=[0], **changes)
    recipe = OmegaConf.to_container(OmegaConf.structured(config))
    del recipe["out"]
    path = folder / "tiny.yaml"
    path.write_text(OmegaConf.to_yaml(recipe))
    return path
