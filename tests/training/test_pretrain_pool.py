"""MADDPG pool pretraining: tiny teams train with the shared loop and become pools that act alike."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from vom_torchrl.cli import main
from vom_torchrl.envs import make_env
from vom_torchrl.errors import VomError
from vom_torchrl.opponents import OpponentPool
from vom_torchrl.pretraining.conventions import TERRITORIES
from vom_torchrl.pretraining.maddpg import TEAM, get_team, member_params, pretrain_pool, team_setup
from vom_torchrl.pretraining.report import acceptance, random_team
from vom_torchrl.tasks import get_task
from vom_torchrl.training.loop import run

PREDATOR_PREY = get_task("predator_prey")

TASKS = ["double_speaker_listener", "predator_prey", "spread"]


@pytest.fixture
def tiny_team(tiny):
    def make(task: str, **overrides):
        return tiny(task=task, variant="maddpg", num_envs=4, frames_per_batch=100, total_frames=200,
                    warmup_frames=100, eval_episodes=4, **overrides)

    return make


@pytest.fixture
def every_pool_accepted(monkeypatch: pytest.MonkeyPatch) -> None:
    """Acceptance passes every member: tiny teams are not competent, and these tests check what an
    accepted pool's files hold, not the rule."""
    from vom_torchrl.pretraining import maddpg as module

    def accept(pool, backend="vmas"):
        return {"members": [1.0] * len(pool), "scripted_mean": 1.0, "random_mean": 0.0, "threshold": 0.5,
                "accepted": True, "episodes_per_member": 200, "reference_learner": "test", "rule": "test"}

    monkeypatch.setattr(module, "acceptance", accept)


@pytest.mark.parametrize("task", TASKS)
def test_pool_members_act_as_the_trained_team(task: str, tiny_team) -> None:
    config = tiny_team(task)
    result = run(config, team_setup)
    params = member_params(config)
    kind = "team_mlp_code" if get_team(task).speaks_code else "team_mlp"
    members = [{"id": 0, "description": "test"}]
    pool = OpponentPool(get_task(task), kind, {k: v[None] for k, v in params.items()}, members, "test")

    setup = team_setup(config)
    setup.learner.loss.load_state_dict(torch.load(result.run_dir / "checkpoint.pt",
                                                  weights_only=True)["learners"]["policy"]["loss"])
    env = make_env(task, "vmas", num_envs=3, pool=pool, seed=1)
    obs = env.rollout(10)["opponent", "observation"].flatten(0, 1)  # [N, n_opp, obs]
    team = get_team(task)
    full = torch.zeros(obs.shape[0], len(team.agents), obs.shape[-1])  # agents' MLPs are independent
    full[:, team.kept] = obs
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        expected = setup.learner.loss.actor_network(TensorDict({(TEAM, "observation"): full}, [obs.shape[0]]))
    assert torch.equal(pool.act(obs, torch.zeros(obs.shape[0], dtype=torch.long)),
                       expected[TEAM, "action"][:, team.kept])


@pytest.mark.slow
def test_pretrain_pool_judges_and_writes_only_accepted_pools(tiny_team, tmp_path: Path) -> None:
    """A tiny budget trains nothing competent: the verdict says so and no pool file appears."""
    verdict = pretrain_pool(tiny_team("spread"), [0, 1], tmp_path / "runs", tmp_path / "pools")
    assert len(verdict["members"]) == 2
    gap = verdict["scripted_mean"] - verdict["random_mean"]
    assert verdict["threshold"] == pytest.approx(verdict["random_mean"] + 0.5 * gap)
    assert verdict["accepted"] == all(r >= verdict["threshold"] for r in verdict["members"])
    assert len(verdict["agreement"]["matrix"]) == 2
    written = tmp_path / "pools" / "spread" / "maddpg.json"
    assert written.exists() == verdict["written"] == (verdict["accepted"] and verdict["agreement"]["distinct"])
    # a second call resumes the finished runs instead of training again
    again = pretrain_pool(tiny_team("spread"), [0, 1], tmp_path / "runs")
    assert again["members"] == verdict["members"]


@pytest.mark.slow
def test_an_accepted_pool_is_written_with_its_report(tiny_team, tmp_path: Path, every_pool_accepted: None) -> None:
    """The manifest carries the acceptance table, the agreement and each member's frames and wall clock."""
    config = tiny_team("predator_prey")
    verdict = pretrain_pool(config, [3, 4], tmp_path / "runs", tmp_path / "pools")
    assert verdict["written"], verdict["agreement"]
    pool = OpponentPool.load(tmp_path / "pools" / "predator_prey" / "maddpg.json", PREDATOR_PREY)
    assert (pool.report["acceptance"]["accepted"]
            and pool.report["agreement"]["matrix"] == verdict["agreement"]["matrix"])
    assert [m["seed"] for m in pool.members] == [3, 4]
    assert all(m["frames"] == 200 and m["wall_clock_s"] > 0 for m in pool.members)
    assert (pool.command.startswith("vom pretrain-pool predator_prey --seeds 3 4 ")
            and "total_frames=200" in pool.command)


@pytest.mark.slow
def test_a_named_pool_gets_its_own_file_and_command(tiny_team, tmp_path: Path, every_pool_accepted: None) -> None:
    """``--name unseen``: one team of a seed kept out of the training pool, in a file of its own,
    and the command that remakes it says so; a scripted pool of that name is never replaced."""
    verdict = pretrain_pool(tiny_team("predator_prey"), [5], tmp_path / "runs", tmp_path / "pools", name="unseen")
    assert verdict["written"] and not (tmp_path / "pools" / "predator_prey" / "maddpg.json").exists()
    pool = OpponentPool.load(tmp_path / "pools" / "predator_prey" / "unseen.json", PREDATOR_PREY)
    assert pool.name == "unseen" and len(pool) == 1 and pool.command.startswith(
        "vom pretrain-pool predator_prey --seeds 5 --name unseen ")
    OpponentPool.shipped(PREDATOR_PREY, "scripted").save(tmp_path / "pools" / "predator_prey")
    with pytest.raises(VomError, match="was made by vom make-scripted-pools, not vom pretrain-pool"):
        pretrain_pool(tiny_team("predator_prey"), [5], tmp_path / "runs", tmp_path / "pools", name="scripted")
    with pytest.raises(VomError, match="--name '../x' is not a plain name"):
        pretrain_pool(tiny_team("predator_prey"), [5], tmp_path / "runs", tmp_path / "pools", name="../x")


@pytest.mark.slow
def test_an_extended_pool_keeps_the_other_pools_teams_first_and_unchanged(tiny_team, tmp_path: Path,
                                                                       every_pool_accepted: None) -> None:
    """``--name many --extend maddpg``: the extended pool's members, then one team per new seed,
    judged as one pool; the command that remakes it names both."""
    pools = tmp_path / "pools" / "predator_prey"
    pretrain_pool(tiny_team("predator_prey"), [3], tmp_path / "runs", tmp_path / "pools")
    base = OpponentPool.load(pools / "maddpg.json", PREDATOR_PREY)
    verdict = pretrain_pool(tiny_team("predator_prey"), [4], tmp_path / "runs", tmp_path / "pools", name="many",
                            extend=base)
    assert verdict["written"] and len(verdict["members"]) == 2
    many = OpponentPool.load(pools / "many.json", PREDATOR_PREY)
    assert [m["seed"] for m in many.members] == [3, 4] and [m["id"] for m in many.members] == [0, 1]
    assert all(torch.equal(many.params[k][0], v[0]) for k, v in base.params.items())
    assert many.command.startswith("vom pretrain-pool predator_prey --seeds 4 --name many --extend maddpg ")


def test_acceptance_of_the_scripted_pool_against_random() -> None:
    verdict = acceptance(OpponentPool.shipped(PREDATOR_PREY))
    assert verdict["scripted_mean"] > verdict["random_mean"]
    assert len(random_team(PREDATOR_PREY, 5)) == 5


def test_overrides_after_the_seeds_are_overrides_not_seeds() -> None:
    """``--seeds 0 1 convention_weight=1.0`` (as docs/diverse-pools.md writes it): argparse's
    ``nargs='+'`` would read the override as a seed and fail on ``int('convention_weight=1.0')``."""
    from vom_torchrl.cli import build_parser

    args, _ = build_parser().parse_known_args(
        ["pretrain-pool", "spread", "total_frames=500", "--seeds", "0", "1", "convention_weight=1.0", "--name", "x"])
    assert args.seeds == [0, 1] and args.overrides == ["total_frames=500", "convention_weight=1.0"] and args.name == "x"


def test_speaker_listener_has_no_learned_pool(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(VomError, match="no learned pool for speaker_listener"):
        get_team("speaker_listener")
    assert main(["pretrain-pool", "speaker_listener", "--seeds", "0"]) == 2
    assert "no learned pool for speaker_listener" in capsys.readouterr().err


def test_the_embedded_default_is_the_shipped_recipe() -> None:
    """One source of truth: the schedule is written in the packaged YAML only, the repository's
    ``recipes/`` is that folder, and the recipe given again changes nothing."""
    from vom_torchrl.config import RECIPES
    from vom_torchrl.pretraining.maddpg import POOL_RECIPE, pool_config

    assert (Path(__file__).parents[2] / "recipes").resolve() == RECIPES.resolve()
    default = pool_config()
    assert (default.variant, default.lr_actor, default.batch_size,
            default.updates_per_batch) == ("maddpg", 1e-2, 1024, 25)
    assert pool_config(POOL_RECIPE) == default


def test_the_unseen_predator_team_was_accepted_and_acts_unlike_every_training_team() -> None:
    """The shipped ``unseen`` predator-prey pool: one MADDPG team of a seed outside the ``maddpg``
    pool's, competent by the same rule, and distinct from each training team by the same bar."""
    from vom_torchrl.pretraining.report import MAX_AGREEMENT, pool_agreement

    training, unseen = OpponentPool.shipped(PREDATOR_PREY, "maddpg"), OpponentPool.shipped(PREDATOR_PREY, "unseen")
    assert unseen.report["acceptance"]["accepted"] and unseen.command.endswith("--name unseen")
    assert {m["seed"] for m in unseen.members}.isdisjoint(m["seed"] for m in training.members)
    params = {k: torch.cat([training.params[k], unseen.params[k]]) for k in training.params}
    both = OpponentPool(PREDATOR_PREY, training.kind, params,
                        [*training.members, {**unseen.members[0], "id": len(training)}], "test", name="test")
    assert max(pool_agreement(both)["matrix"][-1][:-1]) <= MAX_AGREEMENT


def test_the_many_predator_pool_is_the_thesis_teams_and_fifteen_more_all_accepted_and_distinct() -> None:
    """The shipped ``many`` predator-prey pool: the ``maddpg`` pool's five teams, weights and all,
    then fifteen teams of new seeds, every one competent and no two alike by the pool's bar."""
    from vom_torchrl.pretraining.report import MAX_AGREEMENT

    thesis, many = OpponentPool.shipped(PREDATOR_PREY, "maddpg"), OpponentPool.shipped(PREDATOR_PREY, "many")
    seeds = [m["seed"] for m in many.members]
    assert len(many) == 20 and len(set(seeds)) == 20 and seeds[:5] == [m["seed"] for m in thesis.members]
    assert all(torch.equal(many.params[k][:5], v) for k, v in thesis.params.items())
    agreement = many.report["agreement"]
    assert many.report["acceptance"]["accepted"] and len(agreement["matrix"]) == 20
    assert agreement["distinct"] and agreement["max"] <= MAX_AGREEMENT
    assert "--name many --extend maddpg" in many.command


def _spread_team_observation(agents: torch.Tensor, landmarks: torch.Tensor) -> torch.Tensor:
    """The three spread agents' observations ``[3, 18]`` of absolute positions, in mpe2's layout:
    vel, pos, landmarks relative, the other two agents relative (in agent order), comm."""
    rows = []
    for i in range(3):
        others = torch.cat([agents[j] - agents[i] for j in range(3) if j != i])
        rows.append(torch.cat([torch.zeros(2), agents[i], (landmarks - agents[i]).flatten(), others, torch.zeros(4)]))
    return torch.stack(rows)


@pytest.mark.parametrize(("seed", "expected"), [(0, [0, 1, 2]), (1, [1, 2, 0])], ids=["by_index", "by_index_rotated"])
def test_the_landmark_convention_rewards_each_agent_for_the_landmark_its_rule_gives_it(seed: int,
                                                                                      expected: list[int]) -> None:
    """Agents 1-2 by the member's assignment rule (seed mod 5), agent 0 the landmark left over."""
    from vom_torchrl.pretraining.conventions import LandmarkConvention

    agents = torch.tensor([[0.0, 0.0], [0.5, 0.5], [-0.5, 0.2]])
    landmarks = torch.tensor([[0.3, -0.4], [0.9, 0.1], [-0.2, 0.8]])
    step = TensorDict({(TEAM, "observation"): _spread_team_observation(agents, landmarks)[None],
                       (TEAM, "reward"): torch.full((1, 3, 1), -2.0)}, [1])
    shaped = LandmarkConvention(seed, 0.5, (TEAM, "observation"), (TEAM, "reward"))._step(TensorDict({}, [1]), step)
    distance = (landmarks[expected] - agents).norm(dim=-1)
    torch.testing.assert_close(shaped.get((TEAM, "reward")), (-2.0 - 0.5 * distance).reshape(1, 3, 1))


def test_the_landmark_convention_reads_one_view_so_a_near_tie_leaves_the_learner_a_landmark() -> None:
    """Rule ``leave_learner_nearest`` with landmarks 0 and 1 equally near the learner: agent_2's
    view, off by 1e-3, makes landmark 1 the learner's nearest where agent_1's makes it 0, and each
    agent's own view then sends both to landmark 2 (a shaped run failed so on index -1). Read from
    agent_1's view alone, the rule gives them two landmarks, and agent 0 the third."""
    from vom_torchrl.opponents.scripted import assigned_landmarks, team_landmarks
    from vom_torchrl.pretraining.conventions import LandmarkConvention

    agents = torch.tensor([[0.0, 0.0], [-0.9, 0.3], [-0.1, -0.5]])
    landmarks = torch.tensor([[0.2, 0.4], [-0.2, -0.4], [0.8, 0.8]])
    seen = _spread_team_observation(agents, landmarks)
    seen[2, 4:6] += 1e-3
    assert assigned_landmarks(seen[1:])[4].tolist() == [2, 2]  # each agent's own view
    assert team_landmarks(seen[1])[4].tolist() == [2, 1]
    step = TensorDict({(TEAM, "observation"): seen[None], (TEAM, "reward"): torch.zeros(1, 3, 1)}, [1])
    shaped = LandmarkConvention(4, 1.0, (TEAM, "observation"), (TEAM, "reward"))._step(TensorDict({}, [1]), step)
    torch.testing.assert_close(shaped.get((TEAM, "reward"))[0, 0, 0], -(landmarks[0] - agents[0]).norm())


def test_one_view_and_each_agents_own_agree_where_the_views_agree() -> None:
    """On consistent views (absolute positions, no tie) :func:`team_landmarks` gives every rule's
    assignment that each agent computes for itself."""
    from vom_torchrl.opponents.scripted import assigned_landmarks, team_landmarks

    generator = torch.Generator().manual_seed(0)
    observations = torch.stack([_spread_team_observation(torch.rand(3, 2, generator=generator) * 2 - 1,
                                                         torch.rand(3, 2, generator=generator) * 2 - 1)
                                for _ in range(64)])
    assert torch.equal(team_landmarks(observations[:, 1]), assigned_landmarks(observations[:, 1:]))


def test_a_convention_is_refused_where_the_task_has_none_and_for_a_learner(tiny, tiny_team, tmp_path: Path) -> None:
    from vom_torchrl.train.run import check_config

    with pytest.raises(VomError, match="convention_weight shapes the teams of spread, predator_prey; "
                                       "double_speaker_listener has no convention"):
        pretrain_pool(tiny_team("double_speaker_listener", convention_weight=1.0), [0], tmp_path / "runs")
    assert not (tmp_path / "runs").exists()
    with pytest.raises(VomError, match="convention_weight and convention shape the teams of vom pretrain-pool"):
        check_config(tiny(task="spread", convention_weight=1.0))
    with pytest.raises(VomError, match="convention must be one of pursuit, territory on predator_prey, got 'herd'"):
        pretrain_pool(tiny_team("predator_prey", convention_weight=1.0, convention="herd"), [0], tmp_path / "runs")
    with pytest.raises(VomError, match="convention=territory names the shaping that convention_weight weighs"):
        pretrain_pool(tiny_team("predator_prey", convention="territory"), [0], tmp_path / "runs")
    assert not (tmp_path / "runs").exists()


def test_a_shaped_member_says_its_convention_and_its_command_keeps_the_weight(tiny_team, tmp_path: Path,
                                                                            every_pool_accepted: None) -> None:
    config = tiny_team("spread", convention_weight=1.0)
    pretrain_pool(config, [3], tmp_path / "runs", tmp_path / "pools", name="diverse")
    pool = OpponentPool.load(tmp_path / "pools" / "spread" / "diverse.json", get_task("spread"))
    assert pool.members[0]["description"] == ("MADDPG team, seed 3, shaped toward landmark-assignment rule "
                                              "'left_to_right'")
    assert "convention_weight=1.0" in pool.command


@pytest.mark.parametrize("seed", range(5))
def test_the_pursuit_convention_rewards_each_predator_for_its_strategys_target(seed: int) -> None:
    """Member ``seed`` is shaped by the weight times each predator's distance from its target
    under the scripted pool's strategy ``seed mod 5``, predator by predator."""
    from vom_torchrl.opponents.scripted import pursuit_targets
    from vom_torchrl.pretraining.conventions import PursuitConvention

    torch.manual_seed(seed)
    obs = torch.randn(4, 3, 16)
    step = TensorDict({(TEAM, "observation"): obs, (TEAM, "reward"): torch.zeros(4, 3, 1)}, [4])
    shaped = PursuitConvention(seed, 2.0, (TEAM, "observation"), (TEAM, "reward"))._step(TensorDict({}, [4]), step)
    expected = -2.0 * pursuit_targets(obs)[seed].norm(dim=-1, keepdim=True)
    torch.testing.assert_close(shaped.get((TEAM, "reward")), expected)


@pytest.mark.parametrize(("seed", "inside", "outside"), [
    (0, [0.6, 0.2], [-0.6, 0.2]), (1, [-0.3, 0.7], [0.3, 0.7]), (2, [-0.4, -0.5], [0.4, -0.5]),
    (3, [0.8, -0.1], [0.8, 0.1]), (4, [0.1, -0.1], [0.6, 0.0])], ids=list(TERRITORIES))
def test_the_territory_convention_charges_a_predator_for_its_depth_inside_its_teams_region(
        seed: int, inside: list[float], outside: list[float]) -> None:
    """Member ``seed`` keeps out of region ``seed mod 5``: a quadrant's depth is the lesser
    coordinate inside it, the centre's how far inside its disc; outside the region it pays nothing."""
    from vom_torchrl.pretraining.conventions import CENTRE_RADIUS, TerritoryConvention

    obs = torch.zeros(1, 3, 16)
    on_an_axis = [0.0, 0.9]  # in no quadrant's inside, and outside the centre's disc
    obs[0, :, 2:4] = torch.tensor([inside, outside, on_an_axis])
    step = TensorDict({(TEAM, "observation"): obs, (TEAM, "reward"): torch.ones(1, 3, 1)}, [1])
    shaped = TerritoryConvention(seed, 2.0, (TEAM, "observation"), (TEAM, "reward"))._step(TensorDict({}, [1]), step)
    depth = CENTRE_RADIUS - torch.tensor(inside).norm() if seed == 4 else torch.tensor(inside).abs().min()
    torch.testing.assert_close(shaped.get((TEAM, "reward"))[0, :, 0], torch.stack([1 - 2 * depth, torch.tensor(1.),
                                                                                  torch.tensor(1.)]))


def test_a_members_convention_is_named_from_its_family_and_seed() -> None:
    from vom_torchrl.pretraining.conventions import member_convention

    assert member_convention("predator_prey", "territory", 7) == "territory kept out of 'south_west'"
    assert member_convention("predator_prey", None, 7) == "pursuit strategy 'surround'"  # the task's first family
