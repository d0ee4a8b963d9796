"""Learned opponent pools: MADDPG teams trained with the shared loop, judged, and written as pools.

Each task's opponent side is trained as a *team* of cooperating agents with per-agent actors and a
centralised twin critic over every team member's observation and action (MADDPG, with the same
:class:`GumbelTD3Loss` as the learner); one seed gives one pool member.

* double_speaker_listener: both agents learn to move while speaking member ``m``'s fixed code (the
  thesis's overlapping speaker codes, :data:`~vom_torchrl.opponents.scripted.OVERLAPPING_CODES`), so
  member ``m``'s partner (agent_1) has learned to follow messages in its own code;
* predator_prey: the three predators learn to catch a prey that runs away (:func:`fleeing_prey`);
* spread: all three agents learn to cover the landmarks; agents 1-2 become the opponent team.

A pool is accepted only if every member is competent against the task's reference learner and the
members differ (:mod:`vom_torchrl.pretraining.report` says what both mean).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import torch
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from torch import nn

from vom_torchrl.registry import Registry
from vom_torchrl.config import RECIPES, SEED, load_config
from vom_torchrl.envs.make_env import multi_agent_env
from vom_torchrl.errors import VomError
from vom_torchrl.io import check_plain_name
from vom_torchrl.modules.actor import GumbelOneHot
from vom_torchrl.modules.agentwise import AgentwiseMLP, CentralCritic
from vom_torchrl.opponents.pool import OpponentPool, refuse_replacing_another_commands_pool
from vom_torchrl.pretraining.conventions import get_convention, member_convention
from vom_torchrl.pretraining.report import acceptance, pool_agreement
from vom_torchrl.opponents.reference import fleeing_prey
from vom_torchrl.opponents.scripted import N_COLOURS, overlapping_codes, speak_code
from vom_torchrl.tasks import MOVE_ACTIONS, THESIS_SYMBOLS, get_task
from vom_torchrl.training.checkpoint import read_checkpoint
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.training.loop import CHECKPOINT, Setup, load_learned, run
from vom_torchrl.training.policy_learners import td3_learner

TEAM, PARTNER = "team", "partner"
POOL_NAME = "maddpg"
PRETRAIN_COMMAND = "vom pretrain-pool"
#: the kinds of pool this module writes
LEARNED_KINDS = ("team_mlp", "team_mlp_code")


#: the embedded pretraining default (the original MADDPG schedule): what it changes of TrainConfig's defaults
POOL_RECIPE = RECIPES / "maddpg_pool.yaml"


def pool_config(recipe: str | Path | None = None, overrides: list[str] | None = None) -> TrainConfig:
    """What ``vom pretrain-pool`` trains: the embedded default, the user's recipe, the overrides."""
    return load_config(TrainConfig(), [POOL_RECIPE, recipe], overrides)


@dataclass(frozen=True)
class Team:
    """Who learns in a task's pretraining, which of them the pool keeps, who else plays."""

    agents: tuple[str, ...]
    kept: slice
    partner: tuple[str, ...] = ()
    speaks_code: bool = False


TEAMS: Registry[Team] = Registry.of("team", {
    "double_speaker_listener": Team(("agent_0", "agent_1"), slice(1, 2), speaks_code=True),
    "predator_prey": Team(("adversary_0", "adversary_1", "adversary_2"), slice(0, 3), partner=("agent_0",)),
    "spread": Team(("agent_0", "agent_1", "agent_2"), slice(1, 3)),
})


def get_team(task: str) -> Team:
    name = get_task(task).name
    if name not in TEAMS:
        raise VomError(f"no learned pool for {name}: its opponent is a scripted speaker; "
                       f"pretrainable tasks: {', '.join(TEAMS)}")
    return TEAMS[name]


class _CodeSpeaker(nn.Module):
    """Appends the symbol that a fixed code gives each agent's observed colour (obs 8:11)."""

    code: torch.Tensor

    def __init__(self, code: torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("code", code)

    def forward(self, obs: torch.Tensor, move: torch.Tensor) -> torch.Tensor:
        code = self.code.expand(*obs.shape[:-2], N_COLOURS)
        return torch.cat([move, speak_code(obs[..., 8 : 8 + N_COLOURS], code)], -1)


def member_code(seed: int) -> torch.Tensor:
    """The overlapping code that the team of ``seed`` speaks (seeds cycle through the five codes)."""
    codes = overlapping_codes()
    return codes[seed % len(codes)]


def _team_actor(config: TrainConfig, team: Team, obs_dim: int, seed: int) -> TensorDictModuleBase:
    net = AgentwiseMLP(len(team.agents), obs_dim, MOVE_ACTIONS, config.depth, config.width)
    logits = TensorDictModule(net, in_keys=[(TEAM, "observation")], out_keys=[(TEAM, "logits")])
    move_key = (TEAM, "move") if team.speaks_code else (TEAM, "action")
    moves = TensorDictModule(GumbelOneHot([MOVE_ACTIONS]), in_keys=[(TEAM, "logits")], out_keys=[move_key])
    if not team.speaks_code:
        return TensorDictSequential(logits, moves)
    speaker = TensorDictModule(_CodeSpeaker(member_code(seed)), in_keys=[(TEAM, "observation"), move_key],
                               out_keys=[(TEAM, "action")])
    return TensorDictSequential(logits, moves, speaker)


def team_setup(config: TrainConfig) -> Setup:
    """The shared loop's view of pretraining: a team env, its MADDPG actor and critic."""
    spec, team = get_task(config.task), get_team(config.task)
    # resolved once, for both envs; a task without a convention is refused here
    convention = get_convention(spec.name, config.convention) if config.convention_weight else None
    groups = {TEAM: list(team.agents), **({PARTNER: list(team.partner)} if team.partner else {})}
    obs_dim = spec.opponent_obs_dim
    action_dim = MOVE_ACTIONS + (THESIS_SYMBOLS if team.speaks_code else 0)
    torch.manual_seed(config.seed)
    with torch.device(config.device):  # the networks where they run, as the learner's are
        actor = _team_actor(config, team, obs_dim, config.seed)
        critic = TensorDictModule(
            CentralCritic(len(team.agents), obs_dim, action_dim, config.depth, config.width),
            in_keys=[(TEAM, "observation"), (TEAM, "action")], out_keys=[(TEAM, "state_action_value")],
        )
        policy: TensorDictModuleBase = actor
        if team.partner:  # the prey runs from the predators, in the partner group
            prey = fleeing_prey()
            prey = TensorDictModule(prey.module, in_keys=[(PARTNER, "observation")], out_keys=[(PARTNER, "action")])
            policy = TensorDictSequential(actor, prey)
        learner = td3_learner(config, actor, critic, action=(TEAM, "action"), logits=(TEAM, "logits"),
                              state_action_value=(TEAM, "state_action_value"), reward=(TEAM, "reward"))

    def env(num_envs: int):
        shaping = ([convention.shaping(config.seed, config.convention_weight, (TEAM, "observation"), (TEAM, "reward"))]
                   if convention is not None else [])
        return multi_agent_env(spec, config.backend, num_envs, config.seed, "vector", groups, shaping,
                               device=torch.device(config.device))

    return Setup(env(config.num_envs), env(config.eval_episodes), policy, [learner], spec.name, spec.episode_length,
                 reward_key=(TEAM, "reward"), id_key=None)


def member_params(run_config: TrainConfig) -> dict[str, torch.Tensor]:
    """The kept agents' actor weights from the finished run of ``run_config``, in the pool's layout
    (no member dim): the team's actor is built as the run built it, its checkpoint loaded, and the
    weights read from its per-agent MLP, layer by layer."""
    team, setup = get_team(run_config.task), team_setup(run_config)
    path = Path(str(run_config.run_dir)) / CHECKPOINT
    for env in (setup.env, setup.eval_env):  # only the networks are read
        env.close(raise_if_closed=False)
    load_learned(setup, read_checkpoint(path), path)
    net = next(m for m in setup.learners[0].loss.actor_network.modules() if isinstance(m, AgentwiseMLP))
    params = {f"w{i}": w.detach()[team.kept].clone() for i, w in enumerate(net.weights)}
    params |= {f"b{i}": b.detach()[team.kept].clone() for i, b in enumerate(net.biases)}
    if team.speaks_code:
        params["code"] = member_code(run_config.seed)
    return params


def pretrain_pool(config: TrainConfig, seeds: list[int], out_dir: Path, pool_dir: Path | None = None,
                  name: str | None = None, extend: OpponentPool | None = None) -> dict[str, Any]:
    """Train one MADDPG team per seed (resuming finished or killed runs), judge, and write the pool.

    The pool is written (to ``pool_dir/TASK/NAME.*``) only if every member is competent and no two
    members act alike (:mod:`vom_torchrl.pretraining.report`); the verdict says why either way and
    lands in the manifest's ``report`` beside the command that regenerates the pool. ``name``
    (default ``maddpg``) gives a pool of other seeds its own file (``unseen``: teams never met in
    training); it never replaces a pool that pretraining did not make. ``extend``: a pretrained
    pool whose members come first, unchanged (``many``: the thesis's five teams and fifteen more),
    judged with the new ones as one pool; its seeds are refused in ``seeds``.
    """
    name = POOL_NAME if name is None else name
    spec = get_task(config.task)
    team = get_team(spec.name)
    _refuse_bad_request(config, spec.name, seeds, name)
    kind = LEARNED_KINDS[1] if team.speaks_code else LEARNED_KINDS[0]
    if extend is not None:
        _check_extendable(extend, spec.name, kind, seeds)
    if pool_dir is not None:
        refuse_replacing_another_commands_pool(pool_dir / spec.name / f"{name}.json", spec, PRETRAIN_COMMAND)
    command = pretrain_command(spec.name, seeds, config, name, extend)
    members: list[dict[str, Any]] = [dict(m) for m in extend.members] if extend is not None else []
    params: list[dict[str, torch.Tensor]] = []
    for seed in seeds:
        run_dir = out_dir / f"{spec.name}-s{seed}"
        run_config = replace(config, seed=seed, variant="maddpg", run_dir=str(run_dir))
        checkpoint = run_dir / CHECKPOINT
        result = run(run_config, team_setup, resume=checkpoint.exists())
        params.append(member_params(run_config))
        members.append({
            "id": len(members), "made_by": "maddpg", "seed": seed,
            "description": f"MADDPG team, seed {seed}" + (
                f", shaped toward {member_convention(spec.name, config.convention, seed)}"
                if config.convention_weight else ""),
            "frames": result.frames, "updates": result.updates, "wall_clock_s": round(result.wall_clock_s, 1),
            "final_team_return": result.final_eval["eval/return_mean"], "command": command,
        })
    pool = OpponentPool(spec, kind, _stacked_after(extend, params), members, command, name=name)
    verdict = acceptance(pool, config.backend)
    agreement = pool_agreement(pool, config.backend)
    verdict.update(agreement=agreement, written=verdict["accepted"] and agreement["distinct"] and pool_dir is not None)
    for member, value in zip(pool.members, verdict["members"]):
        member["acceptance_team_return"] = value
    pool.report = {"acceptance": {k: v for k, v in verdict.items() if k not in ("agreement", "written")},
                   "agreement": agreement}
    if verdict["written"] and pool_dir is not None:  # written implies a folder to write to
        pool.save(pool_dir / spec.name)
    return verdict


def _refuse_bad_request(config: TrainConfig, task: str, seeds: list[int], name: str) -> None:
    """Refuse, before any team trains, seeds that repeat or fall out of range, a name that is not a
    plain file name, and a convention that is not weighed or that the task does not have."""
    bad = [s for s in seeds if not SEED.holds(s)]
    if bad or len(set(seeds)) != len(seeds):
        raise VomError(f"--seeds must be distinct, each {SEED}, got {' '.join(map(str, seeds))}")
    check_plain_name(name, "--name")
    if config.convention is not None and not config.convention_weight:
        raise VomError(f"convention={config.convention} names the shaping that convention_weight weighs, and "
                       "convention_weight is 0: set it above 0")
    if config.convention_weight:
        get_convention(task, config.convention)  # a task without one, a bad name


def _stacked_after(extend: OpponentPool | None, params: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """The new teams' parameters stacked member-first, after ``extend``'s teams where it is given;
    an extended pool trained with other network sizes is refused, since its tensors cannot stack."""
    stacked = {k: torch.stack([p[k] for p in params]) for k in params[0]}
    if extend is None:
        return stacked
    layout = {k: list(v.shape[1:]) for k, v in stacked.items()}
    if {k: list(v.shape[1:]) for k, v in extend.params.items()} != layout:
        raise VomError(f"--extend {extend.name}: its teams' parameters differ from the new teams' ({layout}): "
                       "it was trained with other network sizes and cannot be extended")
    return {k: torch.cat([extend.params[k].to(v), v]) for k, v in stacked.items()}


def _check_extendable(extend: OpponentPool, task: str, kind: str, seeds: list[int]) -> None:
    """``extend`` is a pretrained pool of ``task``'s kind whose teams none of ``seeds`` trains again."""
    if extend.task.name != task or extend.kind != kind:
        raise VomError(f"--extend {extend.name}: a {extend.task.name} pool of kind {extend.kind!r}; "
                       f"{task}'s teams are {kind!r}")
    again = sorted(set(seeds) & {m.get("seed") for m in extend.members})
    if again:
        raise VomError(f"--extend {extend.name} already holds the teams of seed {', '.join(map(str, again))}; "
                       "leave them out of --seeds")


def pretrain_command(task: str, seeds: list[int], config: TrainConfig, name: str = POOL_NAME,
                     extend: OpponentPool | None = None) -> str:
    """The command that regenerates the pool: every key that differs from the embedded default."""
    keep, default = {"task", "seed", "variant", "run_dir"}, pool_config()
    changed = [f"{k}={getattr(config, k)}" for k in asdict(config)
               if k not in keep and getattr(config, k) != getattr(default, k)]
    named = ([] if name == POOL_NAME else [f"--name {name}"]) + ([] if extend is None else [f"--extend {extend.name}"])
    return " ".join([f"{PRETRAIN_COMMAND} {task} --seeds {' '.join(map(str, seeds))}", *named, *changed])
