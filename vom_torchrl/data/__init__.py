"""Replay buffers for collector batches: episode sequences for recurrent learners, transitions otherwise."""

from __future__ import annotations

from vom_torchrl.data.replay import (
    EpisodeReplay,
    TransitionReplay,
    make_episode_replay,
    make_transition_replay,
)

__all__ = ["EpisodeReplay", "TransitionReplay", "make_episode_replay", "make_transition_replay"]
