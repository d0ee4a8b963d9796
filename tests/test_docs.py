"""The code in the docs runs: every Python block of docs/extending.md, in order, in one namespace."""

from __future__ import annotations

import re
from pathlib import Path

from vom_torchrl.training.opponent_model_kinds import OPPONENT_MODELS
from vom_torchrl.training.policy_learners import LEARNERS
from vom_torchrl.training.variants import VARIANTS

DOC = Path(__file__).parents[1] / "docs" / "extending.md"


def test_extending_examples_run(tmp_path: Path, capsys) -> None:
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    assert len(blocks) >= 4
    namespace = {"RUN_DIR": str(tmp_path)}
    try:
        for block in blocks:
            exec(compile(block, str(DOC), "exec"), namespace)  # noqa: S102: the project's own docs
    finally:  # the examples register names; leave the registries as the other tests expect them
        LEARNERS.pop("td3_one_critic", None)
        VARIANTS.pop("blank_context", None)
        OPPONENT_MODELS.pop("triplet_only", None)
    *returns, iicr = map(float, capsys.readouterr().out.split())
    assert len(returns) == 2 and all(v < 0 for v in returns)
    assert iicr > 0
