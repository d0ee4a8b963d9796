"""``vom select-pool``: from a cross-played candidate pool, the members whose best responses differ most.

A pool rewards an opponent model only where its members call for different responses
(docs/pools.md). Pretraining can make teams that *act* differently (its agreement check), but not
aim at teams that must be *answered* differently: that is only measured afterwards, by the
cross-play matrix. So a pool that can reward a model is chosen after the fact. Of the members of a
candidate pool whose matrix ``vom cross-play`` measured, this takes the ``size`` members with the
largest modelling gap as a share of the distance from random to the whole-pool NOM agent, judges
them as pretraining judges a pool (competent, distinct), and writes them as a pool only if the
share reaches ``min_gap_share``. Otherwise it says how far the best subset got and writes nothing.
The candidates trained are the budget: more seeds, more subsets to choose from.

The share of a subset is read from the candidates' matrix: its cells are the same best responses
against the same members. Its scale uses the whole-pool NOM agent of the *candidate* pool, the one
the matrix has; ``vom cross-play`` on the written pool measures the pool's own.
"""

from __future__ import annotations

import itertools
import shlex
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from vom_torchrl.config import COUNT, UNIT, Interval, load_saved_config
from vom_torchrl.crossplay.config import CrossPlayConfig
from vom_torchrl.crossplay.run import gap_share
from vom_torchrl.envs.make_env import resolve_pool
from vom_torchrl.errors import VomError
from vom_torchrl.evaluation.curves import mean_and_2se
from vom_torchrl.io import check_plain_name, read_manifest
from vom_torchrl.opponents.pool import SHIPPED_POOLS, OpponentPool, refuse_replacing_another_commands_pool
from vom_torchrl.pretraining.report import ACCEPT_EPISODES, acceptance, pool_agreement
from vom_torchrl.tasks import get_task

SELECT_COMMAND = "vom select-pool"


@dataclass
class SelectPoolConfig:
    """Which cross-play folder to choose from, how many members to keep, the bar, where to write."""

    cross_play: str = ""  # a vom cross-play folder (its cross_play.yaml and cross_play.json)
    size: int = 5  # members of the written pool
    min_gap_share: float = 0.2  # the bar: modelling gap / (whole-pool NOM − random)
    name: str = "diverse"  # the written pool's name
    pool_dir: str | None = None  # default: the package's shipped pools
    acceptance_episodes: int = ACCEPT_EPISODES  # per member, for the competence check

    limits: ClassVar[dict[str, Interval]] = {"size": COUNT, "min_gap_share": UNIT, "acceptance_episodes": COUNT}


def subset_scores(matrix: dict[str, Any], positions: tuple[int, ...]) -> dict[str, Any]:
    """The modelling gap (± 2 s.e. over seeds) of the members at ``positions`` of the matrix, and
    its share of random → whole-pool NOM over the same members."""
    gaps = []
    for columns in matrix["per_seed"]:  # [best response to m, plays m'] for one seed
        diagonal = [columns[i][i] for i in positions]
        off = [columns[i][j] for i in positions for j in positions if i != j]
        gaps.append(sum(diagonal) / len(diagonal) - sum(off) / len(off))
    gap, two_se = mean_and_2se(gaps)
    nom = sum(matrix["whole_pool"]["per_member"][i] for i in positions) / len(positions)
    floor = sum(matrix["random"]["per_member"][i] for i in positions) / len(positions)
    return {"members": [matrix["members"][i] for i in positions], "modelling_gap": [gap, two_se],
            "whole_pool_nom": nom, "random": floor, "gap_share": gap_share(gap, nom, floor)}


def best_subset(matrix: dict[str, Any], size: int) -> dict[str, Any]:
    """The ``size`` members with the largest gap share (the first in order among equals)."""
    count = len(matrix["members"])
    if not 2 <= size <= count:
        raise VomError(f"size={size}: the matrix has {count} members; a pool chosen from it needs 2 to {count}")
    scored = [subset_scores(matrix, positions) for positions in itertools.combinations(range(count), size)]
    if all(s["gap_share"] is None for s in scored):
        raise VomError("the whole-pool NOM agent is no better than random against the candidates: "
                       "no gap share to choose by; train the best responses longer")
    return max(scored, key=lambda s: -float("inf") if s["gap_share"] is None else s["gap_share"])


def load_cross_play(folder: Path) -> tuple[CrossPlayConfig, dict[str, Any]]:
    """The cross-play folder's config and matrix, refused in one line where either is missing.

    The config is read as saved: its ``imports:`` do not run from a folder."""
    if not (folder / "cross_play.yaml").is_file():
        raise VomError(f"{folder} is not a vom cross-play folder: no cross_play.yaml")
    config = load_saved_config(CrossPlayConfig(), folder / "cross_play.yaml")
    return config, read_manifest(folder / "cross_play.json", "cross-play matrix")


def select_pool(config: SelectPoolConfig) -> tuple[dict[str, Any], Path]:
    """Choose, judge and write the pool; returns the chosen subset's scores and the manifest path."""
    check_plain_name(config.name, "name")
    folder = Path(config.cross_play)
    cross_play, matrix = load_cross_play(folder)
    spec = get_task(cross_play.task)
    candidates = resolve_pool(spec, cross_play.pool)
    digest = candidates.digest()
    if matrix.get("pool_digest", digest) != digest:
        raise VomError(f"pool {cross_play.pool!r} changed since {folder} was played: run vom cross-play again")
    pool_dir = Path(config.pool_dir) if config.pool_dir else SHIPPED_POOLS
    manifest = pool_dir / spec.name / f"{config.name}.json"
    refuse_replacing_another_commands_pool(manifest, spec, SELECT_COMMAND)
    chosen = best_subset(matrix, config.size)
    bar = f"{config.min_gap_share:.0%} of random -> whole-pool NOM"
    if chosen["gap_share"] is None or chosen["gap_share"] < config.min_gap_share:
        raise VomError(f"no {config.size} members of pool {candidates.name!r} reach a modelling gap of {bar}: "
                       f"the best, members {chosen['members']}, has {chosen['gap_share']:.0%} "
                       f"(gap {chosen['modelling_gap'][0]:.2f}); no pool written")
    picked = candidates.subset(chosen["members"])
    verdict = acceptance(picked, cross_play.train.backend, config.acceptance_episodes)
    agreement = pool_agreement(picked, cross_play.train.backend)
    if not (verdict["accepted"] and agreement["distinct"]):
        why = "not every member is competent" if not verdict["accepted"] else "two members act alike"
        raise VomError(f"members {chosen['members']} of pool {candidates.name!r} reach the gap but fail the "
                       f"acceptance: {why}; no pool written")
    for member, value in zip(picked.members, verdict["members"]):
        member["acceptance_team_return"] = value
    command = select_command(config)
    report = {"acceptance": verdict, "agreement": agreement,
              "selection": {"candidates": candidates.name, "candidate_digest": digest,
                            "cross_play": str(folder), "min_gap_share": config.min_gap_share, **chosen},
              "cross_play": {k: v for k, v in matrix.items() if k != "per_seed"}}
    pool = OpponentPool(spec, picked.kind, picked.params, picked.members, command, name=config.name,
                        report=report)
    return chosen, pool.save(pool_dir / spec.name)


def select_command(config: SelectPoolConfig) -> str:
    """The command that makes the pool again, with every key that differs from the defaults."""
    default = SelectPoolConfig()
    keys = [f"{k}={getattr(config, k)}" for k in ("size", "min_gap_share", "name", "pool_dir", "acceptance_episodes")
            if getattr(config, k) != getattr(default, k)]
    return shlex.join([*SELECT_COMMAND.split(), config.cross_play, *keys])


def selection_summary(chosen: dict[str, Any]) -> str:
    """The members kept, their gap and its share, in two lines."""
    gap, two_se = chosen["modelling_gap"]
    return (f"members {chosen['members']}: modelling gap {gap:.2f} ± {two_se:.2f}, "
            f"{chosen['gap_share']:.0%} of random ({chosen['random']:.2f}) -> whole-pool NOM "
            f"({chosen['whole_pool_nom']:.2f})\n")
