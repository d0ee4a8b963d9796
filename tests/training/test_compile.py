"""``compile: true``: the compiled loss trains as the eager one does (to rounding), saves the same
checkpoint keys, and falls back to eager with one line where the compiler fails."""

from __future__ import annotations

import pytest
import torch
from torchrl.collectors import Collector
from torchrl.envs.utils import RandomPolicy

from vom_torchrl.train.run import learner_setup
from vom_torchrl.training.checkpoint import run_identity
from vom_torchrl.training.compile import CompiledLoss
from vom_torchrl.training.learner import Learner

UPDATES = 20
#: inductor fuses and reorders the float32 sums of the loss and its backward, so compiled and eager
#: agree to rounding, which 20 Adam steps carry into the weights, not bit for bit
TOLERANCE = {"rtol": 1e-4, "atol": 1e-5}


def learner(config) -> tuple[Learner, list]:
    """The policy learner of ``config`` and ``UPDATES`` batches of random play from its env."""
    setup = learner_setup(config)
    setup.eval_env.close()
    collector = Collector(setup.env, RandomPolicy(setup.env.full_action_spec), frames_per_batch=200, total_frames=200)
    for batch in collector:
        setup.learner.store(batch)
    torch.manual_seed(1)
    return setup.learner, [setup.learner.replay.sample() for _ in range(UPDATES)]


def losses(learner: Learner, batches: list) -> list[torch.Tensor]:
    """``(loss_actor, loss_qvalue)`` of every update, each drawn from a seed of its own."""
    outs = []
    for i, batch in enumerate(batches):
        torch.manual_seed(i)
        out = learner.update(i, batch.clone())
        outs.append(torch.stack([out["loss_actor"], out["loss_qvalue"]]))
    return outs


@pytest.mark.slow
def test_compiled_updates_match_eager_ones(tiny, capsys) -> None:
    eager, batches = learner(tiny())
    compiled, _ = learner(tiny(compile=True))
    assert isinstance(compiled.compute_loss, CompiledLoss)
    for a, b in zip(losses(eager, batches), losses(compiled, batches)):
        torch.testing.assert_close(b, a, **TOLERANCE)
    assert "compile: unavailable" not in capsys.readouterr().err  # compiled indeed, not fallen back
    mine, theirs = compiled.loss.state_dict(), eager.loss.state_dict()
    assert list(mine) == list(theirs)  # no ``_orig_mod.`` prefix: the checkpoint keys are the eager run's
    for key in theirs:
        torch.testing.assert_close(mine[key], theirs[key], **TOLERANCE)


def test_a_failing_compiler_says_so_once_and_trains_eager(tiny, monkeypatch, capsys) -> None:
    def broken(fn, **options):
        def call(*args):
            raise RuntimeError("InvalidCxxCompiler: No working C++ compiler found\nthe rest of the story")
        return call

    monkeypatch.setattr(torch, "compile", broken)
    eager, batches = learner(tiny())
    fallen, _ = learner(tiny(compile=True))
    capsys.readouterr()
    for a, b in zip(losses(eager, batches[:4]), losses(fallen, batches[:4])):
        assert torch.equal(a, b)  # eager throughout: the very same numbers
    assert capsys.readouterr().err.splitlines() == [
        "compile: unavailable here (InvalidCxxCompiler: No working C++ compiler found); the learner runs eager"]


def test_compile_is_part_of_the_run(tiny) -> None:
    """A run may not resume with ``compile`` flipped: compiled and eager agree to rounding only, and a
    resume is exact or refused (``tests/training/test_resume_keys.py``)."""
    assert run_identity(tiny(compile=True), None) != run_identity(tiny(), None)
