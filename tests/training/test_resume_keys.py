"""Resume is exact or refused: every key a resume may change leaves the numbers as an
uninterrupted run with the new value would have them, and every other key is refused by name."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from vom_torchrl.errors import VomError
from vom_torchrl.train.run import train
from vom_torchrl.training.checkpoint import BUDGET_KEYS, REPORTING_KEYS, RESUMABLE_KEYS
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.training.loop import CHECKPOINT

#: each reporting key, altered on resume (run_dir is the folder resumed, so it cannot differ)
ALTERED = {"progress": True, "wandb": True, "wandb_project": "another-project", "imports": ["vom_torchrl.keys"]}
#: keys a resume may change that leave training alone: the final parameters match an uninterrupted
#: run with the new value (the learning rates and clipping change training by design: an
#: uninterrupted run at the new rate is another experiment, so only their application is checked,
#: in tests/training/test_loop.py)
EVALUATION = {"eval_episodes": 3}
#: keys that change the numbers, each with another value: a resume with it is refused
REFUSED = {"checkpoint_every": 100, "eval_every": 100, "compile": True, "threads": 2, "seed": 1, "gamma": 0.9,
           "batch_size": 16}


def _params(run_dir: Path) -> dict[str, torch.Tensor]:
    return torch.load(run_dir / CHECKPOINT, weights_only=True)["learners"]["policy"]["loss"]


def test_every_key_is_classified() -> None:
    assert set(ALTERED) | {"run_dir"} == set(REPORTING_KEYS)
    assert set(EVALUATION) <= set(RESUMABLE_KEYS)
    assert not set(REFUSED) & (set(REPORTING_KEYS) | set(BUDGET_KEYS) | set(RESUMABLE_KEYS))
    assert {"checkpoint_every", "compile", "threads"} <= set(TrainConfig.__dataclass_fields__) - set(REPORTING_KEYS)


@pytest.mark.slow
@pytest.mark.parametrize(("key", "value"), [*ALTERED.items(), *EVALUATION.items()], ids=[*ALTERED, *EVALUATION])
def test_a_reporting_key_changed_on_resume_leaves_the_numbers(tiny, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                               key: str, value) -> None:
    monkeypatch.setenv("WANDB_SILENT", "true")
    straight = train(tiny(run_dir=str(tmp_path / "straight"), **{key: value}))
    cut = tiny(run_dir=str(tmp_path / "cut"), total_frames=200)
    train(cut)
    resumed = train(tiny(run_dir=cut.run_dir, **{key: value}), resume=True)
    a, b = _params(straight.run_dir), _params(resumed.run_dir)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    if key not in EVALUATION:  # fewer evaluation episodes give another mean
        assert straight.final_eval == resumed.final_eval


@pytest.mark.parametrize(("key", "value"), REFUSED.items(), ids=list(REFUSED))
def test_a_key_that_changes_the_numbers_is_refused_on_resume(tiny, tmp_path: Path, key: str, value) -> None:
    cut = tiny(run_dir=str(tmp_path / "cut"), total_frames=200)
    train(cut)
    with pytest.raises(VomError, match=f"belongs to another run: {key}="):
        train(tiny(run_dir=cut.run_dir, **{key: value}), resume=True)
