"""The task registry says what the thesis says (chapter 5, DESIGN.md)."""

from __future__ import annotations

import pytest

from vom_torchrl.errors import VomError
from vom_torchrl.tasks import TASKS, get_task


def test_thesis_dims() -> None:
    dims = {t.name: (t.learner_obs_dim, t.learner_action_heads) for t in TASKS.values()}
    assert dims == {
        "speaker_listener": (13, (5,)),
        "double_speaker_listener": (16, (5, 5)),
        "predator_prey": (14, (5,)),
        "spread": (18, (5,)),
    }
    assert {t.episode_length for t in TASKS.values()} == {25}


def test_roles() -> None:
    assert get_task("predator_prey").learner == "agent_0"  # we control the prey
    assert get_task("predator_prey").opponents == ("adversary_0", "adversary_1", "adversary_2")
    assert get_task("spread").agents == ("agent_0", "agent_1", "agent_2")
    assert get_task("speaker_listener").agents == ("speaker_0", "listener_0")


def test_unknown_task() -> None:
    with pytest.raises(VomError, match="unknown task 'simple_tag'; known tasks: speaker_listener"):
        get_task("simple_tag")
