"""Shared fixtures: tiny sizes and one thread, so the suite stays fast on 2 cores."""

from __future__ import annotations

import pytest
import torch

from vom_torchrl.tasks import TASKS

torch.set_num_threads(1)

TASK_NAMES = list(TASKS)


@pytest.fixture(params=TASK_NAMES)
def task(request: pytest.FixtureRequest) -> str:
    return request.param
