"""Learned opponent pools: MADDPG teams trained with the shared loop, judged, and written as pools.

Each task's opponent side is trained as a *team* of cooperating agents with per-agent actors and a
centralised twin critic over every team member's observation and action (MADDPG, with the same
:class:`GumbelTD3Loss` as the learner); one seed gives one pool member.

* double_speaker_listener: both agents learn to move while speaking member ``m``'s fixed code, so
  member ``m``'s partner (agent_1) has learned to follow messages in its own code;
* predator_prey: the three predators learn to catch a prey that runs away (:func:`fleeing_prey`);
* spread: all three agents learn to cover the landmarks; agents 1-2 become the opponent team.

A pool is accepted only if every member's team return, against a fixed reference learner, beats
both the scripted pool's and a random team's by ``ACCEPT_MARGIN`` of the gap between those two.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import torch
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from torch import nn

from vom_torchrl.envs.make_env import make_env, multi_agent_env
from vom_torchrl.errors import VomError
from vom_torchrl.modules.actor import GumbelOneHot
from vom_torchrl.modules.agentwise import AgentwiseMLP, CentralCritic
from vom_torchrl.opponents.pool import OpponentPool
from vom_torchrl.opponents.reference import fleeing_prey, reference_learner
from vom_torchrl.opponents.scripted import N_COLOURS, cyclic_codes, speak_code
from vom_torchrl.tasks import MOVE_ACTIONS, THESIS_SYMBOLS, get_task
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.training.evaluate import evaluate
from vom_torchrl.training.loop import CHECKPOINT, Setup, make_models, run

TEAM, PARTNER = "team", "partner"
#: share of the random-to-scripted gap by which every learned member must beat both baselines
ACCEPT_MARGIN = 0.1
ACCEPT_EPISODES = 200
POOL_NAME = "maddpg"


#: the embedded pretraining default; ``recipes/maddpg_pool.yaml`` spells out the same values
POOL_DEFAULTS = replace(
    TrainConfig(), variant="maddpg", backend="vmas", num_envs=20, total_frames=60_000, frames_per_batch=500,
    warmup_frames=5_000, updates_per_batch=125, batch_size=256, replay_capacity=60_000, gamma=0.95,
    lr_actor=1e-3, lr_critic=1e-3, depth=3, width=64, eval_every=5_000, eval_episodes=50,
    checkpoint_every=10_000, progress=False,
)


@dataclass(frozen=True)
class Team:
    """Who learns in a task's pretraining, which of them the pool keeps, who else plays."""

    agents: tuple[str, ...]
    kept: slice
    partner: tuple[str, ...] = ()
    speaks_code: bool = False


TEAMS = {
    "double_speaker_listener": Team(("agent_0", "agent_1"), slice(1, 2), speaks_code=True),
    "predator_prey": Team(("adversary_0", "adversary_1", "adversary_2"), slice(0, 3), partner=("agent_0",)),
    "spread": Team(("agent_0", "agent_1", "agent_2"), slice(1, 3)),
}


def get_team(task: str) -> Team:
    name = get_task(task).name
    if name not in TEAMS:
        raise VomError(f"no learned pool for {name}: its opponent is a scripted speaker; pretrainable tasks: {', '.join(TEAMS)}")
    return TEAMS[name]


class _CodeSpeaker(nn.Module):
    """Appends the symbol that a fixed code gives each agent's observed colour (obs 8:11)."""

    def __init__(self, code: torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("code", code)

    def forward(self, obs: torch.Tensor, move: torch.Tensor) -> torch.Tensor:
        code = self.code.expand(*obs.shape[:-2], N_COLOURS)
        return torch.cat([move, speak_code(obs[..., 8 : 8 + N_COLOURS], code)], -1)


def _team_actor(config: TrainConfig, team: Team, obs_dim: int, member: int) -> TensorDictModuleBase:
    net = AgentwiseMLP(len(team.agents), obs_dim, MOVE_ACTIONS, config.depth, config.width)
    logits = TensorDictModule(net, in_keys=[(TEAM, "observation")], out_keys=[(TEAM, "logits")])
    move_key = (TEAM, "move") if team.speaks_code else (TEAM, "action")
    moves = TensorDictModule(GumbelOneHot([MOVE_ACTIONS]), in_keys=[(TEAM, "logits")], out_keys=[move_key])
    if not team.speaks_code:
        return TensorDictSequential(logits, moves)
    speaker = TensorDictModule(_CodeSpeaker(cyclic_codes()[member]), in_keys=[(TEAM, "observation"), move_key],
                               out_keys=[(TEAM, "action")])
    return TensorDictSequential(logits, moves, speaker)


def team_setup(config: TrainConfig) -> Setup:
    """The shared loop's view of pretraining: a team env, its MADDPG actor and critic."""
    spec, team = get_task(config.task), get_team(config.task)
    groups = {TEAM: list(team.agents), **({PARTNER: list(team.partner)} if team.partner else {})}
    obs_dim = spec.opponent_obs_dim
    action_dim = MOVE_ACTIONS + (THESIS_SYMBOLS if team.speaks_code else 0)
    torch.manual_seed(config.seed)
    actor = _team_actor(config, team, obs_dim, config.seed % len(cyclic_codes()))
    critic = TensorDictModule(
        CentralCritic(len(team.agents), obs_dim, action_dim, config.depth, config.width),
        in_keys=[(TEAM, "observation"), (TEAM, "action")], out_keys=[(TEAM, "state_action_value")],
    )
    policy: TensorDictModuleBase = actor
    if team.partner:  # the prey runs from the predators, in the partner group
        prey = fleeing_prey()
        prey = TensorDictModule(prey.module, in_keys=[(PARTNER, "observation")], out_keys=[(PARTNER, "action")])
        policy = TensorDictSequential(actor, prey)

    def env(num_envs: int):
        return multi_agent_env(spec.name, config.backend, num_envs, config.seed, "serial", groups)

    models = make_models(config, actor, critic, action=(TEAM, "action"), logits=(TEAM, "logits"),
                         state_action_value=(TEAM, "state_action_value"), reward=(TEAM, "reward"))
    return Setup(env(config.num_envs), env(config.eval_episodes), policy, models,
                 reward_key=(TEAM, "reward"), id_key=None)


def member_params(run_dir: Path, task: str, seed: int) -> dict[str, torch.Tensor]:
    """The kept agents' actor weights from a finished run, in the pool's layout (no member dim)."""
    team = get_team(task)
    loss = torch.load(run_dir / CHECKPOINT, weights_only=True)["loss"]
    prefix = "actor_network_params.module.0.module."
    params = {}
    for kind, short in (("weights", "w"), ("biases", "b")):
        layers = sorted(k for k in loss if k.startswith(prefix + kind + "."))
        for i, key in enumerate(sorted(layers, key=lambda k: int(k.rsplit(".", 1)[1]))):
            params[f"{short}{i}"] = loss[key][team.kept].clone()
    if team.speaks_code:
        params["code"] = cyclic_codes()[seed % len(cyclic_codes())]
    return params


def team_return(task: str, pool: OpponentPool, backend: str = "vmas", episodes: int = ACCEPT_EPISODES,
                seed: int = 7) -> list[float]:
    """Each member's mean team return (the opponents' reward) against the reference learner."""
    ids = [i % len(pool) for i in range(episodes * len(pool))]
    env = make_env(task, backend, len(ids), pool, seed=seed, opponent_id=ids)
    metrics = evaluate(env, reference_learner(task, pool), get_task(task).episode_length, seed,
                       reward_key=("opponent", "reward"))
    return [metrics[f"eval/return_opponent_{m}"] for m in range(len(pool))]


def random_team(task: str, size: int) -> OpponentPool:
    spec = get_task(task)
    heads = torch.tensor(spec.opponent_action_heads).expand(size, -1)
    members = [{"id": i, "description": "uniformly random team (baseline)"} for i in range(size)]
    return OpponentPool(task, "uniform_random", {"heads": heads}, members, "baseline", name="random")


def acceptance(task: str, pool: OpponentPool, backend: str = "vmas") -> dict[str, Any]:
    """The acceptance table of a candidate pool: member returns beside both baselines."""
    learned = team_return(task, pool, backend)
    scripted = team_return(task, OpponentPool.shipped(task), backend)
    randomised = team_return(task, random_team(task, len(pool)), backend)
    scripted_mean, random_mean = sum(scripted) / len(scripted), sum(randomised) / len(randomised)
    bar = max(scripted_mean, random_mean) + ACCEPT_MARGIN * abs(scripted_mean - random_mean)
    return {
        "members": learned, "scripted_mean": scripted_mean, "random_mean": random_mean,
        "threshold": bar, "accepted": all(r > bar for r in learned),
    }


def pretrain_pool(config: TrainConfig, seeds: list[int], out_dir: Path, pool_dir: Path | None = None) -> dict[str, Any]:
    """Train one MADDPG team per seed (resuming finished or killed runs), judge, and write the pool."""
    spec = get_task(config.task)
    get_team(spec.name)
    members, params = [], []
    for seed in seeds:
        run_config = replace(config, seed=seed, variant="maddpg", run_dir=str(out_dir / f"{spec.name}-s{seed}"))
        checkpoint = Path(run_config.run_dir) / CHECKPOINT
        result = run(run_config, team_setup, resume=checkpoint.exists())
        params.append(member_params(result.run_dir, spec.name, seed))
        members.append({
            "id": len(members), "description": f"MADDPG team, seed {seed}", "made_by": "maddpg", "seed": seed,
            "frames": result.frames, "final_team_return": result.final_eval["eval/return_mean"],
            "command": pretrain_command(spec.name, seeds, config),
        })
    kind = "team_mlp_code" if get_team(spec.name).speaks_code else "team_mlp"
    stacked = {k: torch.stack([p[k] for p in params]) for k in params[0]}
    pool = OpponentPool(spec.name, kind, stacked, members, pretrain_command(spec.name, seeds, config), name=POOL_NAME)
    verdict = acceptance(spec.name, pool, config.backend)
    for member, value in zip(pool.members, verdict["members"]):
        member["acceptance_team_return"] = value
    if verdict["accepted"] and pool_dir is not None:
        pool.save(pool_dir / spec.name)
    return verdict


def pretrain_command(task: str, seeds: list[int], config: TrainConfig) -> str:
    return f"vom pretrain-pool {task} --seeds {' '.join(map(str, seeds))} total_frames={config.total_frames}"

