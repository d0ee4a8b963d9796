"""Judging an opponent pool: is every member competent, and do the members really differ?

* **Acceptance** (:func:`acceptance`): a member is competent when its team return against the task's
  reference learner, over :data:`ACCEPT_EPISODES` episodes, is at least the random team's plus
  :data:`ACCEPT_SHARE` of the random-to-scripted gap. The bar asks for competence, not for beating a
  hand-tuned script: the thesis's pools are MADDPG teams from different seeds, not experts.
* **Agreement** (:func:`pool_agreement`): the share of shared opponent observations on which two
  members choose the same action. A pool whose members always agree is one opponent; one whose
  members never agree gives the opponent away in a single step. The thesis's speakers overlap.
"""

from __future__ import annotations

from typing import Any

import torch

from torchrl.envs import TransformedEnv

from vom_torchrl.envs.make_env import check_backend, learner_env
from vom_torchrl.evaluation.metrics import action_agreement
from vom_torchrl.keys import OPPONENT_REWARD
from vom_torchrl.opponents.pool import OpponentPool
from vom_torchrl.opponents.reference import reference_learner, reference_name
from vom_torchrl.tasks import TaskSpec
from vom_torchrl.training.evaluate import evaluate

#: share of the random-to-scripted gap every member's team return must reach
ACCEPT_SHARE = 0.5
ACCEPT_EPISODES = 200
#: two members that agree on more of the shared observations than this are too alike to keep apart
MAX_AGREEMENT = 0.9
#: shared observations for the agreement: 100 episodes of 25 steps
AGREEMENT_EPISODES = 100


def team_return(pool: OpponentPool, backend: str = "vmas", episodes: int = ACCEPT_EPISODES,
                seed: int = 7) -> list[float]:
    """Each member's mean team return (the opponents' reward) against the reference learner."""
    ids = [i % len(pool) for i in range(episodes * len(pool))]
    torch.manual_seed(seed)  # the random team draws its actions from torch's generator
    env = _env(pool, backend, ids, seed)
    metrics = evaluate(env, reference_learner(pool), pool.task.episode_length, seed, reward_key=OPPONENT_REWARD)
    return [metrics[f"eval/return_opponent_{m}"] for m in range(len(pool))]


def _env(pool: OpponentPool, backend: str, ids: list[int], seed: int) -> TransformedEnv:
    """Sub-environment ``i`` against member ``ids[i]``, on the CPU."""
    check_backend(backend)
    return learner_env(pool.task, backend, len(ids), pool, seed, torch.device("cpu"), opponent_id=ids)


def random_team(spec: TaskSpec, size: int) -> OpponentPool:
    heads = torch.tensor(spec.opponent_action_heads).expand(size, -1)
    members = [{"id": i, "description": "uniformly random team (baseline)"} for i in range(size)]
    return OpponentPool(spec, "uniform_random", {"heads": heads}, members, "baseline", name="random")


def acceptance(pool: OpponentPool, backend: str = "vmas", episodes: int = ACCEPT_EPISODES) -> dict[str, Any]:
    """The acceptance table of a candidate pool: member returns beside both baselines and the bar."""
    learned = team_return(pool, backend, episodes)
    scripted = team_return(OpponentPool.shipped(pool.task), backend, episodes)
    randomised = team_return(random_team(pool.task, len(pool)), backend, episodes)
    scripted_mean, random_mean = sum(scripted) / len(scripted), sum(randomised) / len(randomised)
    bar = random_mean + ACCEPT_SHARE * (scripted_mean - random_mean)
    return {
        "members": learned, "scripted_mean": scripted_mean, "random_mean": random_mean, "threshold": bar,
        "accepted": all(r >= bar for r in learned), "episodes_per_member": episodes,
        "reference_learner": reference_name(reference_learner(pool)),
        "rule": f"every member >= random mean + {ACCEPT_SHARE:g} x (scripted mean - random mean)",
    }


def shared_observations(pool: OpponentPool, backend: str = "vmas",
                        episodes: int = AGREEMENT_EPISODES, seed: int = 11) -> torch.Tensor:
    """Opponent observations ``[N, n_opp, obs]`` from episodes against the reference learner, the
    members spread evenly over the episodes, so every member is judged on the same states."""
    ids = [i % len(pool) for i in range(episodes)]
    torch.manual_seed(seed)  # the simulator's first reset draws from torch's generator
    env = _env(pool, backend, ids, seed)
    with torch.no_grad():
        rollout = env.rollout(pool.task.episode_length, reference_learner(pool), break_when_any_done=False)
    env.close(raise_if_closed=False)
    return rollout["opponent", "observation"].flatten(0, 1)


def pool_agreement(pool: OpponentPool, backend: str = "vmas", episodes: int = AGREEMENT_EPISODES) -> dict[str, Any]:
    """Pairwise action agreement of the members on shared observations, and whether they differ."""
    obs = shared_observations(pool, backend, episodes)
    actions = torch.stack([pool.act(obs, torch.full(obs.shape[:1], m, dtype=torch.long)) for m in range(len(pool))])
    matrix = action_agreement(actions)
    off = matrix[~torch.eye(len(pool), dtype=torch.bool)]
    return {
        "matrix": [[round(v, 4) for v in row] for row in matrix.tolist()],
        "max": off.max().item() if off.numel() else 1.0,
        "mean": off.mean().item() if off.numel() else 1.0,
        "observations": obs.shape[0],
        "distinct": bool(off.numel() == 0 or off.max().item() <= MAX_AGREEMENT),
    }


def acceptance_table(verdict: dict[str, Any], labels: list[str]) -> str:
    """Markdown: each member's team return beside the baselines and the bar."""
    lines = [f"| member | team return | competent (>= {verdict['threshold']:.2f}) |", "|---|---:|---|"]
    lines += [f"| {label} | {value:.2f} | {'yes' if value >= verdict['threshold'] else 'no'} |"
              for label, value in zip(labels, verdict["members"])]
    lines.append(f"\nrandom team {verdict['random_mean']:.2f}, scripted pool {verdict['scripted_mean']:.2f}, "
                 f"{verdict['episodes_per_member']} episodes per member against the {verdict['reference_learner']}; "
                 f"rule: {verdict['rule']}")
    return "\n".join(lines) + "\n"


def agreement_summary(agreement: dict[str, Any]) -> str:
    if len(agreement["matrix"]) < 2:
        return "one member: no pair of members to compare"
    return (f"members agree on {agreement['mean']:.0%} of {agreement['observations']} shared opponent observations "
            f"on average, {agreement['max']:.0%} at most (distinct: at most {MAX_AGREEMENT:.0%})")


def _matrix_table(matrix: list[list[float]]) -> str:
    ids = range(len(matrix))
    lines = ["| | " + " | ".join(str(i) for i in ids) + " |", "|---" * (len(matrix) + 1) + "|"]
    lines += [f"| **{i}** | " + " | ".join(f"{v:.0%}" for v in row) + " |" for i, row in zip(ids, matrix)]
    return "\n".join(lines) + "\n"


def shipped_pools_report(episodes: int = ACCEPT_EPISODES) -> str:
    """``docs/pools.md``: for every shipped pool, competence by the acceptance rule and how alike
    its members act (``vom pool-report --out docs/pools.md``)."""
    from vom_torchrl.opponents.pool import POOL_ALIASES, SHIPPED_POOLS
    from vom_torchrl.tasks import TASKS

    out = ["# Opponent pools", "",
           "Made by `vom pool-report --out docs/pools.md`. A member is *competent* when its team return",
           f"against the task's reference learner ({episodes} episodes) is at least the random team's plus",
           f"{ACCEPT_SHARE:g} of the random-to-scripted gap; the members of a pool are *distinct* when no two",
           f"choose the same action on more than {MAX_AGREEMENT:.0%} of {AGREEMENT_EPISODES * 25} shared opponent",
           "observations (100 episodes against the reference learner, members spread evenly). An agreement",
           "of 0% means a single step names the opponent; the thesis's speakers overlap.", ""]
    for task, spec in TASKS.items():
        thesis = POOL_ALIASES["thesis"][task]
        out += [f"## {task}", "", f"`thesis` is `{thesis}` here.", ""]
        rows, matrices = [], []
        for manifest in sorted((SHIPPED_POOLS / task).glob("*.json")):
            pool = OpponentPool.load(manifest, spec)
            verdict = acceptance(pool, episodes=episodes)
            agreement = pool_agreement(pool)
            returns = ", ".join(f"{v:.2f}" for v in verdict["members"])
            competent = sum(v >= verdict["threshold"] for v in verdict["members"])
            agreed = (f"{agreement['mean']:.0%} / {agreement['max']:.0%}" if len(pool) > 1
                      else "none: one member")
            rows.append(f"| `{pool.name}` | {pool.kind} | {returns} | {verdict['threshold']:.2f} | "
                        f"{competent}/{len(pool)} | {agreed} | {'yes' if agreement['distinct'] else 'no'} |")
            if len(pool) > 1:
                matrices += [f"`{pool.name}`, agreement of members i and j:", "", _matrix_table(agreement["matrix"])]
            if pool.name == "scripted":  # the task's line below reads the scripted pool's verdict
                reference = verdict
        out += [f"Random team {reference['random_mean']:.2f}, scripted pool {reference['scripted_mean']:.2f} "
                f"(team return against the {reference['reference_learner']}).", "",
                "| pool | kind | team return per member | bar | competent | agreement mean / max | distinct |",
                "|---|---|---|---:|---:|---:|---|", *rows, "", *matrices]
    return "\n".join(out)
