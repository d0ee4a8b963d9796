"""One local Ray instance for the package (starting one takes seconds), and the tiny pipeline recipe
the executor and sweep tests run on every engine."""

from __future__ import annotations

import csv
import json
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


#: the sweep tests' space: two values of one key, two named choices of several
SWEEP_SPACE = {"train.lr_actor": [1.0e-3, 3.0e-4],
               "schedule": {"slow": {"train.updates_per_batch": 2},
                            "fast": {"train.updates_per_batch": 4, "train.batch_size": 16}}}


def sweep_file(folder: Path, **keys) -> Path:
    """A sweep of NOM on the tiny recipe over :data:`SWEEP_SPACE`, writing to ``folder/sweep``;
    ``keys`` change the sweep's keys."""
    recipe = tiny_recipe(folder)
    sweep = {"recipe": recipe.name, "overrides": ["arms=[nom]", "train.total_frames=200"], "out": str(folder / "sweep"),
             "parallel_trials": 4, "objective_arm": "nom", "space": SWEEP_SPACE, **keys}
    path = folder / "sweep.yaml"
    path.write_text(json.dumps(sweep))
    return path


def sweep_rows(out: Path) -> list[dict]:
    """The rows of ``out/trials.csv``."""
    return list(csv.DictReader((out / "trials.csv").open()))


def tiny_recipe(folder: Path, **changes) -> Path:
    """The tiny pipeline (tests/pipeline/conftest.py) as a recipe file: NOM and TOM, one seed."""
    config = tiny_pipeline(folder / "unused", arms=["nom", "tom"], seeds=[0], **changes)
    recipe = OmegaConf.to_container(OmegaConf.structured(config))
    del recipe["out"]
    path = folder / "tiny.yaml"
    path.write_text(OmegaConf.to_yaml(recipe))
    return path
