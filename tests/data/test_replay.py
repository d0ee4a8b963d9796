"""Episode and transition replays on real VMAS collector batches, checked through per-frame markers.

Each collected frame carries ``env_index`` (its sub-environment) and ``step_index`` (its time step
since collection began), and VMAS's ``step_count`` restarts at 0 on every episode: together they say
whether a sampled sequence stays in one sub-environment, in time order, within one episode.
"""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.collectors import Collector

from vom_torchrl.data import EpisodeReplay, make_episode_replay, make_transition_replay
from vom_torchrl.envs import make_env
from vom_torchrl.errors import VomError

NUM_ENVS = 4
STEPS_PER_BATCH = 30
NUM_BATCHES = 8
EPISODE_LENGTH = 25
TOTAL_STEPS = STEPS_PER_BATCH * NUM_BATCHES


@pytest.fixture(scope="module")
def batches() -> list[TensorDictBase]:
    env = make_env("speaker_listener", "vmas", num_envs=NUM_ENVS, seed=0)
    collector = Collector(
        env,
        policy=None,
        frames_per_batch=NUM_ENVS * STEPS_PER_BATCH,
        total_frames=NUM_ENVS * TOTAL_STEPS,
    )
    out = []
    for i, batch in enumerate(collector):
        steps = torch.arange(i * STEPS_PER_BATCH, (i + 1) * STEPS_PER_BATCH)
        envs = torch.arange(NUM_ENVS)
        batch["step_index"] = steps.expand(NUM_ENVS, -1).unsqueeze(-1).clone()
        batch["env_index"] = envs.unsqueeze(-1).expand(-1, STEPS_PER_BATCH).unsqueeze(-1).clone()
        out.append(batch)
    collector.shutdown()
    return out


@pytest.fixture(scope="module")
def observations(batches: list[TensorDictBase]) -> torch.Tensor:
    """Every collected learner observation, indexed [env, step_index]."""
    return torch.cat([batch["agent", "observation"] for batch in batches], dim=1)


def check_sequences(sample: TensorDictBase, seq_len: int, observations: torch.Tensor) -> None:
    offsets = torch.arange(seq_len)
    env = sample["env_index"][..., 0]
    step = sample["step_index"][..., 0]
    count = sample["step_count"][..., 0]
    is_init = sample["is_init"][..., 0]
    assert (env == env[:, :1]).all(), "a sequence mixes sub-environments"
    assert (step - step[:, :1] == offsets).all(), "a sequence is not consecutive in time"
    assert (count - count[:, :1] == offsets).all(), "a sequence crosses an episode boundary"
    assert not is_init[:, 1:].any(), "is_init is set inside a sequence"
    assert torch.equal(is_init[:, 0], count[:, 0] == 0), "is_init[0] disagrees with the episode start"
    assert torch.equal(sample["agent", "observation"], observations[env, step]), "sampled data is not what was stored"


def assert_no_sequence_crosses_an_episode_start(replay: EpisodeReplay) -> None:
    for _ in range(5):
        sample = replay.sample()
        count = sample["step_count"][..., 0]
        assert (count - count[:, :1] == torch.arange(replay.seq_len)).all()
        assert not sample["is_init"][:, 1:].any()


def filled_episode_replay(
    batches: list[TensorDictBase], capacity_steps: int, seq_len: int, batch_size: int
) -> EpisodeReplay:
    replay = make_episode_replay(NUM_ENVS * capacity_steps, NUM_ENVS, seq_len, batch_size)
    for batch in batches:
        replay.extend(batch)
    return replay


@pytest.mark.parametrize("seq_len", [1, 10])
def test_sequences_stay_in_one_episode_of_one_env(
    batches: list[TensorDictBase], observations: torch.Tensor, seq_len: int
) -> None:
    torch.manual_seed(0)
    replay = filled_episode_replay(batches, TOTAL_STEPS, seq_len, batch_size=32)
    starts = []
    for _ in range(5):
        sample = replay.sample()
        assert sample.shape == (32, seq_len)
        check_sequences(sample, seq_len, observations)
        starts.append(sample["is_init"][:, 0, 0])
    starts = torch.cat(starts)
    assert starts.any() and not starts.all(), "sequences should start both at and after episode starts"


def test_episode_length_sequences_are_whole_episodes(batches: list[TensorDictBase], observations: torch.Tensor) -> None:
    torch.manual_seed(0)
    replay = filled_episode_replay(batches, TOTAL_STEPS, EPISODE_LENGTH, batch_size=16)
    sample = replay.sample()
    assert sample.shape == (16, EPISODE_LENGTH)
    check_sequences(sample, EPISODE_LENGTH, observations)
    assert (sample["step_count"][..., 0] == torch.arange(EPISODE_LENGTH)).all()


@pytest.mark.parametrize("seq_len", [10, EPISODE_LENGTH])
def test_wrapped_storage_keeps_the_guarantees(
    batches: list[TensorDictBase], observations: torch.Tensor, seq_len: int
) -> None:
    # 90 steps per env: after 240 steps the seam (row 0) lies at step 180, inside an episode.
    torch.manual_seed(0)
    capacity_steps = 90
    replay = filled_episode_replay(batches, capacity_steps, seq_len, batch_size=12)
    samples = [replay.sample() for _ in range(5)]
    for sample in samples:
        check_sequences(sample, seq_len, observations)
        assert (sample["step_index"] >= TOTAL_STEPS - capacity_steps).all(), "an overwritten step was sampled"
    rows = torch.cat([sample["index"][..., 0] for sample in samples])
    assert (rows.diff(dim=1) < 0).any(), "no sequence runs across the ring buffer's seam"
    if seq_len == EPISODE_LENGTH:
        # The episode cut by the write cursor (steps 225..239) is too short to be sampled.
        assert (torch.cat([sample["step_count"][..., 0] for sample in samples]) == torch.arange(seq_len)).all()


def test_fresh_rollout_starts_a_new_episode(batches: list[TensorDictBase]) -> None:
    # The first batch stops 5 steps into its second episode without a done; storing it twice makes
    # the second copy a fresh rollout right after that cut, which only is_init reveals.
    torch.manual_seed(0)
    first = batches[0]
    assert not first["next", "done"][:, -1].any() and first["is_init"][:, 0].all()
    replay = make_episode_replay(NUM_ENVS * 60, NUM_ENVS, seq_len=10, batch_size=24)
    replay.extend(first)
    replay.extend(first)
    assert_no_sequence_crosses_an_episode_start(replay)


def test_restored_replay_keeps_a_fresh_rollout_apart(batches: list[TensorDictBase]) -> None:
    # The restored buffer has lost the ids of the open episodes; the fresh rollout must still split.
    torch.manual_seed(0)
    replay = filled_episode_replay(batches[:2], capacity_steps=90, seq_len=10, batch_size=24)
    restored = make_episode_replay(NUM_ENVS * 90, NUM_ENVS, seq_len=10, batch_size=24)
    restored.load_state_dict(replay.state_dict())
    restored.extend(batches[0])
    assert_no_sequence_crosses_an_episode_start(restored)


def test_emptied_replay_starts_over(batches: list[TensorDictBase]) -> None:
    torch.manual_seed(0)
    replay = filled_episode_replay(batches[:3], capacity_steps=90, seq_len=10, batch_size=24)
    replay.empty()
    assert len(replay) == 0
    for batch in batches[:2]:
        replay.extend(batch)
    assert len(replay) == NUM_ENVS * 2 * STEPS_PER_BATCH
    assert_no_sequence_crosses_an_episode_start(replay)


def test_transition_replay_samples_flat_batches(batches: list[TensorDictBase]) -> None:
    torch.manual_seed(0)
    replay = make_transition_replay(capacity=200, batch_size=64)
    for batch in batches:
        replay.extend(batch)
    assert len(replay) == 200
    sample = replay.sample()
    assert sample.shape == (64,)
    assert sample["agent", "observation"].shape == (64, 1, 13)
    assert sample["next", "agent", "reward"].shape == (64, 1, 1)
    # The newest 200 frames are the last batch and most of the one before it.
    assert (sample["step_index"] >= TOTAL_STEPS - 2 * STEPS_PER_BATCH).all()


def assert_one_line_error(match: str, call, *args, **kwargs) -> None:
    with pytest.raises(VomError, match=match) as err:
        call(*args, **kwargs)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"capacity": 0}, "capacity must be a positive integer"),
        ({"num_envs": 0}, "num_envs must be a positive integer"),
        ({"batch_size": True}, "batch_size must be a positive integer"),
        ({"capacity": 101}, r"capacity \(101\) must be a multiple of num_envs \(4\)"),
        ({"seq_len": 0}, "seq_len must be a positive integer"),
        ({"seq_len": 26}, "seq_len must be at most capacity // num_envs = 25"),
        ({"batch_size": 5}, "a batch of 5 sequences of 25 steps needs 125 frames, more than the capacity of 100"),
    ],
)
def test_episode_replay_rejects_bad_arguments(kwargs: dict, match: str) -> None:
    arguments = {"capacity": 100, "num_envs": 4, "seq_len": 25, "batch_size": 4} | kwargs
    assert_one_line_error(match, make_episode_replay, **arguments)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"capacity": -1}, "capacity must be a positive integer"),
        ({"batch_size": 0}, "batch_size must be a positive integer"),
        ({"batch_size": 11}, "a batch of 11 transitions is more than the capacity of 10"),
    ],
)
def test_transition_replay_rejects_bad_arguments(kwargs: dict, match: str) -> None:
    assert_one_line_error(match, make_transition_replay, **({"capacity": 10, "batch_size": 4} | kwargs))


def test_sampling_too_early_says_how_much_is_missing(batches: list[TensorDictBase]) -> None:
    episodes = make_episode_replay(NUM_ENVS * 100, NUM_ENVS, seq_len=25, batch_size=10)
    assert_one_line_error("replay holds 0 frames, a batch needs 250", episodes.sample)
    episodes.extend(batches[0])
    assert_one_line_error("replay holds 120 frames, a batch needs 250", episodes.sample)

    transitions = make_transition_replay(capacity=1000, batch_size=200)
    assert_one_line_error("replay holds 0 frames, a batch needs 200", transitions.sample)
    transitions.extend(batches[0])
    assert_one_line_error("replay holds 120 frames, a batch needs 200", transitions.sample)


def test_sampling_without_a_long_enough_episode_piece(batches: list[TensorDictBase]) -> None:
    # Steps 30..59 hold the last 20 steps of one episode and the first 10 of the next.
    replay = make_episode_replay(NUM_ENVS * 60, NUM_ENVS, seq_len=25, batch_size=1)
    replay.extend(batches[1])
    assert_one_line_error("replay holds 120 frames but no 25 consecutive steps of one episode yet", replay.sample)


def test_extend_rejects_batches_that_do_not_fit(batches: list[TensorDictBase]) -> None:
    replay = make_episode_replay(NUM_ENVS * 20, NUM_ENVS, seq_len=5, batch_size=2)
    assert_one_line_error(r"expects batches of shape \[4, T\], got \[2, 30\]", replay.extend, batches[0][:2])
    assert_one_line_error(r"expects batches of shape \[4, T\], got \[120\]", replay.extend, batches[0].reshape(-1))
    assert_one_line_error("a batch of 30 steps per sub-environment does not fit", replay.extend, batches[0])
    no_init = TensorDict({"step_index": batches[0]["step_index"][:, :10]}, batch_size=[NUM_ENVS, 10])
    assert_one_line_error("needs an 'is_init' entry", replay.extend, no_init)
    transitions = make_transition_replay(capacity=100, batch_size=4)
    assert_one_line_error("a batch of 120 frames does not fit a replay of 100 frames", transitions.extend, batches[0])
