"""Opponent pools: storage that executes nothing, clear errors, and members that differ."""

from __future__ import annotations

import json
import pickle
import shutil
from pathlib import Path

import pytest
import torch

from tests.opponents.policies import stand_still
from vom_torchrl.envs import make_env
from vom_torchrl.errors import VomError
from vom_torchrl.opponents import OpponentPool
from vom_torchrl.opponents.pool import SHIPPED_POOLS, write_scripted_pools
from vom_torchrl.tasks import TASKS, get_task

SPEAKER_LISTENER = get_task("speaker_listener")


def _visited_opponent_obs(task: str, steps: int = 50) -> torch.Tensor:
    """Opponent observations [N, n_opp, obs] from rollouts with a random learner and sampled opponents."""
    torch.manual_seed(0)
    env = make_env(task, "vmas", num_envs=16, seed=0)
    return env.rollout(steps, break_when_any_done=False)["opponent", "observation"].flatten(0, 1)


def test_shipped_pools_are_what_the_command_writes(task: str, tmp_path: Path) -> None:
    write_scripted_pools(tmp_path)
    written = sorted(p.name for p in (tmp_path / task).iterdir())
    assert "scripted.json" in written
    for name in written:
        assert (tmp_path / task / name).read_bytes() == (SHIPPED_POOLS / task / name).read_bytes()


def test_every_symbol_of_a_cyclic_pool_hides_the_goal() -> None:
    """Without knowing the speaker, a symbol must not tell the goal colour: NOM's floor is the centroid."""
    from vom_torchrl.opponents.scripted import N_COLOURS

    for name in ("scripted", "cyclic3"):
        codes = OpponentPool.shipped(SPEAKER_LISTENER, name).params["code"]
        for symbol in codes.unique().tolist():
            colours = {c for member in codes.tolist() for c in range(N_COLOURS) if member[c] == symbol}
            assert colours == set(range(N_COLOURS)), f"{name}: symbol {symbol} only ever means {colours}"


def test_the_unseen_speaker_is_in_no_other_pool_and_overlaps_the_thesis_ones() -> None:
    unseen = OpponentPool.shipped(SPEAKER_LISTENER, "unseen").params["code"]
    assert unseen.shape == (1, 3) and len(set(unseen[0].tolist())) == 3  # one injective code
    others = [p.stem for p in (SHIPPED_POOLS / "speaker_listener").glob("*.json") if p.stem != "unseen"]
    assert others, "no other speaker pool to compare against"
    for name in others:
        assert unseen[0].tolist() not in OpponentPool.shipped(SPEAKER_LISTENER, name).params["code"].tolist(), name
    thesis = OpponentPool.shipped(SPEAKER_LISTENER, "thesis").params["code"]
    assert all((thesis[:, colour] == unseen[0, colour]).any() for colour in range(3))  # each symbol one they use


def test_the_many_speakers_are_twenty_codes_whose_symbols_hide_the_goal() -> None:
    """``pool: many``: the thesis's five speakers and fifteen more, every code injective and
    different, the unseen speaker not among them, each (colour, symbol) used by 3 to 5 members."""
    from collections import Counter

    many = OpponentPool.shipped(SPEAKER_LISTENER, "many").params["code"].tolist()
    thesis = OpponentPool.shipped(SPEAKER_LISTENER, "thesis").params["code"].tolist()
    assert len(many) == 20 and many[:5] == thesis and len({tuple(c) for c in many}) == 20
    assert all(len(set(code)) == 3 for code in many)
    assert OpponentPool.shipped(SPEAKER_LISTENER, "unseen").params["code"].tolist()[0] not in many
    uses = Counter((colour, symbol) for code in many for colour, symbol in enumerate(code))
    assert len(uses) == 15 and set(uses.values()) <= {3, 4, 5}


def test_subset_of_a_pool() -> None:
    from vom_torchrl.envs.make_env import resolve_pool

    pool = resolve_pool(SPEAKER_LISTENER, "scripted:1,3")
    assert pool.name == "scripted:1,3" and len(pool) == 2
    assert torch.equal(pool.params["code"], OpponentPool.shipped(SPEAKER_LISTENER).params["code"][[1, 3]])
    assert [m["source_id"] for m in pool.members] == [1, 3]
    with pytest.raises(VomError, match="has members 0..4; cannot take the subset"):
        resolve_pool(SPEAKER_LISTENER, "scripted:4,5")
    with pytest.raises(VomError, match="members after ':' must be integers"):
        resolve_pool(SPEAKER_LISTENER, "scripted:a")


def test_save_load_round_trip(task: str, tmp_path: Path) -> None:
    pool = OpponentPool.scripted(get_task(task))
    loaded = OpponentPool.load(pool.save(tmp_path), get_task(task))
    assert loaded.manifest() == pool.manifest()
    assert all(torch.equal(loaded.params[k], v) for k, v in pool.params.items())


def test_members_are_deterministic_and_measurably_different(task: str) -> None:
    pool = OpponentPool.shipped(get_task(task))
    assert len(pool) == 5
    obs = _visited_opponent_obs(task)
    actions = []
    for member in range(len(pool)):
        ids = torch.full(obs.shape[:1], member)
        first = pool.act(obs, ids)
        assert torch.equal(first, pool.act(obs.clone(), ids)), f"member {member} is not deterministic"
        actions.append(first)
    for i in range(len(pool)):
        for j in range(i + 1, len(pool)):
            disagree = (actions[i] != actions[j]).any(-1).float().mean().item()
            assert disagree > 0.2, f"members {i} and {j} act alike on {1 - disagree:.0%} of visited states"


def test_mixed_ids_are_vectorised(task: str) -> None:
    pool = OpponentPool.shipped(get_task(task))
    obs = _visited_opponent_obs(task, steps=5)
    ids = torch.arange(obs.shape[0]) % len(pool)
    mixed = pool.act(obs, ids)
    for member in range(len(pool)):
        rows = ids == member
        assert torch.equal(mixed[rows], pool.act(obs[rows], ids[rows]))


@pytest.mark.parametrize("member", range(5))
def test_spread_teams_cover_two_distinct_landmarks(member: int) -> None:
    env = make_env("spread", "vmas", num_envs=40, seed=0, opponent_id=member)
    last = env.rollout(25, stand_still)[:, -1]["next", "opponent", "observation"]
    dist = last[..., 4:10].unflatten(-1, (3, 2)).norm(dim=-1)  # [N, 2 opponents, 3 landmarks]
    covered = (dist.min(-1).values < 0.2).all(-1) & (dist.argmin(-1)[:, 0] != dist.argmin(-1)[:, 1])
    assert covered.float().mean() > 0.8


@pytest.mark.parametrize("member", range(5))
def test_double_speaker_partner_reaches_the_landmark_its_code_decodes(member: int) -> None:
    code = OpponentPool.shipped(get_task("double_speaker_listener")).params["code"][member]

    def speak_partner_code(td):
        symbol = code[td["agent", "observation"][..., 8:11].argmax(-1)]
        move = torch.zeros_like(symbol)
        td["agent", "action"] = torch.cat([torch.eye(5)[move], torch.eye(5)[symbol]], -1)
        return td

    env = make_env("double_speaker_listener", "vmas", num_envs=40, seed=0, opponent_id=member)
    td = env.rollout(25, speak_partner_code)[:, -1]
    goal = td["agent", "observation"][..., 8:11].argmax(-1)  # the partner's goal colour
    landmarks = td["next", "opponent", "observation"][..., 2:8].unflatten(-1, (3, 2))
    dist = landmarks.gather(-2, goal[..., None, None].expand(-1, 1, 1, 2)).norm(dim=-1)
    assert (dist < 0.2).float().mean() > 0.8


@pytest.mark.parametrize("member", range(5))
def test_predator_teams_close_in_on_a_standing_prey(member: int) -> None:
    env = make_env("predator_prey", "vmas", num_envs=40, seed=0, opponent_id=member)
    obs = env.rollout(25, stand_still)["agent", "observation"]
    nearest = obs[..., 8:14].unflatten(-1, (3, 2)).norm(dim=-1).min(-1).values
    assert nearest[:, -1].mean() < 0.75 * nearest[:, 0].mean()


def test_speaker_codes_are_distinct_for_every_colour() -> None:
    pool = OpponentPool.shipped(SPEAKER_LISTENER)
    colours = torch.eye(3)[:, None, :]  # 3 observations, one speaker
    for colour in range(3):
        said = [pool.act(colours[colour : colour + 1], torch.tensor([m])).argmax(-1).item() for m in range(5)]
        assert sorted(said) == list(range(5))


# ------------------------------------------------------------------------------------ bad input
SPREAD = get_task("spread")


@pytest.fixture
def saved(tmp_path: Path) -> Path:
    return OpponentPool.scripted(SPREAD).save(tmp_path)


def _edit_manifest(path: Path, **changes) -> None:
    manifest = json.loads(path.read_text())
    manifest.update(changes)
    path.write_text(json.dumps(manifest))


def test_missing_files(saved: Path) -> None:
    saved.with_suffix(".safetensors").unlink()
    with pytest.raises(VomError, match="opponent pool file not found: .*scripted.safetensors"):
        OpponentPool.load(saved, SPREAD)
    with pytest.raises(VomError, match="opponent pool file not found"):
        OpponentPool.load(saved.parent / "other.json", SPREAD)


def test_corrupt_files(saved: Path) -> None:
    saved.write_text("{not json")
    with pytest.raises(VomError, match="corrupt opponent pool manifest"):
        OpponentPool.load(saved, SPREAD)


def test_a_pickle_is_never_unpickled(saved: Path) -> None:
    class Boom:
        def __reduce__(self):
            return (shutil.rmtree, ("/nonexistent-vom-test",))

    saved.with_suffix(".safetensors").write_bytes(pickle.dumps(Boom()))
    with pytest.raises(VomError, match="corrupt opponent pool tensors"):
        OpponentPool.load(saved, SPREAD)


def test_pool_of_another_task_or_dims(saved: Path) -> None:
    with pytest.raises(VomError, match="made for task spread, not predator_prey"):
        OpponentPool.load(saved, get_task("predator_prey"))
    _edit_manifest(saved, opponent_obs_dim=17)
    with pytest.raises(VomError, match="does not fit task spread"):
        OpponentPool.load(saved, SPREAD)


def test_unknown_kind_and_format(saved: Path) -> None:
    _edit_manifest(saved, kind="exec_this")
    with pytest.raises(VomError, match="unknown opponent policy kind 'exec_this'"):
        OpponentPool.load(saved, SPREAD)
    _edit_manifest(saved, format="something-else")
    with pytest.raises(VomError, match="is not an opponent pool manifest"):
        OpponentPool.load(saved, SPREAD)


def test_act_checks_shapes_and_ids() -> None:
    pool = OpponentPool.shipped(get_task("spread"))
    spec = TASKS["spread"]
    obs = torch.zeros(4, spec.n_opponents, spec.opponent_obs_dim)
    with pytest.raises(VomError, match="opponent id out of range"):
        pool.act(obs, torch.tensor([0, 1, 2, 5]))
    with pytest.raises(VomError, match=r"expects opponent observations \[..., 2, 18\]"):
        pool.act(torch.zeros(4, 3, 18), torch.zeros(4, dtype=torch.long))
    with pytest.raises(VomError, match="do not match the batch"):
        pool.act(obs, torch.zeros(3, dtype=torch.long))


def test_pool_names_stay_inside_their_folder(tmp_path) -> None:
    """A manifest's name is a file name: ``../x`` would save outside the folder, and a shipped
    pool name with ``../`` would load a file from outside the package; both are one-line refusals."""
    import pytest

    from vom_torchrl.errors import VomError
    from vom_torchrl.opponents.pool import OpponentPool

    pool = OpponentPool.shipped(SPEAKER_LISTENER, "cyclic3")
    escaped = OpponentPool(SPEAKER_LISTENER, pool.kind, pool.params, pool.members, pool.command, name="../../x")
    with pytest.raises(VomError, match="pool name '../../x' is not a plain name"):
        escaped.save(tmp_path / "pools")
    assert not list(tmp_path.rglob("x.json"))
    with pytest.raises(VomError, match="shipped pool name '../spread/scripted' is not a plain name"):
        OpponentPool.shipped(SPEAKER_LISTENER, "../spread/scripted")
    assert OpponentPool.shipped(SPEAKER_LISTENER, "cyclic3").subset([0, 2]).save(tmp_path).name == "cyclic3:0,2.json"
