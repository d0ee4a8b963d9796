"""The tour: every task on every backend, a random learner against every member of the pool.

A smoke run of the foundation (scenarios, backends, pools, the opponent-sampling transform) in
seconds; it prints what a random learner earns against each opponent, the floor that any learned
agent must beat. The main job is ``vom run``.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field
from typing import ClassVar

import torch
from tqdm import tqdm

from vom_torchrl.config import COUNT, SEED, Interval, check_values
from vom_torchrl.envs.make_env import check_backend, learner_env, resolve_pool
from vom_torchrl.evaluation.curves import mean_and_2se
from vom_torchrl.io import atomic_write_text
from vom_torchrl.opponents.pool import OpponentPool
from vom_torchrl.tasks import TASKS, get_task


@dataclass
class TourConfig:
    """Every key of the tour, with its default (``recipes/tour.yaml`` changes none of them)."""

    tasks: list[str] = field(default_factory=lambda: list(TASKS))  # names from `vom tasks`
    backends: list[str] = field(default_factory=lambda: ["mpe2", "vmas"])  # vmas needs the optional extra
    pool: str = "scripted"  # a shipped pool name (`vom pools`) or the path of a pool manifest (.json)
    episodes_per_opponent: int = 8  # every member is played side by side in one batched env
    seed: int = 0  # the simulators, the opponent schedule and the random learner
    output_dir: str | None = None  # where to write tour_returns.csv and tour_returns.md (None: print only)

    limits: ClassVar[dict[str, Interval]] = {"episodes_per_opponent": COUNT, "seed": SEED}


@dataclass(frozen=True)
class ReturnRow:
    task: str
    backend: str
    opponent_id: int
    episodes: int
    mean: float
    std_err: float


def random_learner_returns(pool: OpponentPool, backend: str, episodes: int, seed: int) -> list[ReturnRow]:
    """Mean episode return of a uniformly random learner against each member of ``pool`` (on its task).

    All members are played side by side: sub-environment ``i`` holds member ``i // episodes``.
    """
    spec = pool.task
    members = len(pool)
    ids = [m for m in range(members) for _ in range(episodes)]
    env = learner_env(spec, backend, len(ids), pool, seed, torch.device("cpu"), opponent_id=ids)
    torch.manual_seed(seed)
    with torch.no_grad():
        rollout = env.rollout(spec.episode_length, break_when_any_done=False)
    env.close()
    returns = rollout["next", "agent", "reward"].sum(dim=1).view(members, episodes)
    rows = []
    for m in range(members):
        mean, two_se = mean_and_2se(returns[m].tolist())
        rows.append(ReturnRow(spec.name, backend, m, episodes, mean, two_se / 2))
    return rows


def run_tour(config: TourConfig) -> list[ReturnRow]:
    specs = [get_task(t) for t in config.tasks]
    for backend in config.backends:
        check_backend(backend)
    check_values(config)
    # every task's pool resolved once: one that does not fit stops the tour before it starts
    pools = {spec.name: resolve_pool(spec, config.pool) for spec in specs}
    cells = [(spec, b) for spec in specs for b in config.backends]
    rows: list[ReturnRow] = []
    with tqdm(cells, desc="tour", unit="cell") as bar:
        for spec, backend in bar:
            bar.set_postfix_str(f"{spec.name} on {backend}")
            rows += random_learner_returns(pools[spec.name], backend, config.episodes_per_opponent, config.seed)
    if config.output_dir is not None:
        atomic_write_text(f"{config.output_dir}/tour_returns.csv", rows_to_csv(rows))
        atomic_write_text(f"{config.output_dir}/tour_returns.md", returns_table(rows))
    return rows


def returns_table(rows: list[ReturnRow]) -> str:
    """Markdown: one line per task and backend, mean return +- 2 standard errors per opponent."""
    members = sorted({r.opponent_id for r in rows})
    head = "| task | backend | " + " | ".join(f"opponent {m}" for m in members) + " |"
    lines = [head, "|" + "---|" * (len(members) + 2)]
    cells: dict[tuple[str, str], dict[int, ReturnRow]] = {}
    for r in rows:
        cells.setdefault((r.task, r.backend), {})[r.opponent_id] = r
    for (task, backend), by_id in cells.items():
        values = [f"{by_id[m].mean:.2f} ± {2 * by_id[m].std_err:.2f}" if m in by_id else "" for m in members]
        lines.append(f"| {task} | {backend} | " + " | ".join(values) + " |")
    return "\n".join(lines) + "\n"


def rows_to_csv(rows: list[ReturnRow]) -> str:
    out = io.StringIO()
    writer = csv.writer(out)
    writer.writerow(["task", "backend", "opponent_id", "episodes", "mean_return", "std_err"])
    for r in rows:
        writer.writerow([r.task, r.backend, r.opponent_id, r.episodes, f"{r.mean:.6f}", f"{r.std_err:.6f}"])
    return out.getvalue()
