"""``vom cross-play``: train a best response to each member, play each against every member.

The run folder::

    runs/cross_play/TASK-POOL/
      best_responses/mM-sS/      NOM trained against member M alone, seed S (a vom train run)
      best_responses/pool-sS/    NOM trained against the whole pool
      rows/NAME.json             that agent's mean greedy return against each member
      cross_play.{json,md,png}   the matrix (mean ± 2 s.e. over seeds) and the modelling gap

A pool is worth modelling when a member's own best response does clearly better against it than
the others' do: the *modelling gap* is the mean diagonal minus the mean off-diagonal cell. The
best responses are independent jobs on the pipeline's executors, and each finished job (a
training run, a row) is reused when the command runs again.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import torch
from omegaconf import OmegaConf
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import RandomPolicy

from vom_torchrl.config import import_modules
from vom_torchrl.crossplay.config import CrossPlayConfig
from vom_torchrl.envs.make_env import make_env, resolve_pool
from vom_torchrl.errors import VomError
from vom_torchrl.evaluation.curves import mean_and_2se, plot_matrix
from vom_torchrl.io import atomic_write_text, folder_lock, read_manifest
from vom_torchrl.opponents.pool import OpponentPool
from vom_torchrl.pipeline.executors import executor_settings, make_executor
from vom_torchrl.pipeline.run import record_invocation
from vom_torchrl.results.cross_play import cross_play_markdown
from vom_torchrl.pipeline.stages import refuse_changed_run, train_job
from vom_torchrl.pipeline.steps import Step, StepFailed
from vom_torchrl.tasks import get_task
from vom_torchrl.train.run import check_config
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.training.evaluate import evaluate
from vom_torchrl.training.loop import EVAL_SEED_OFFSET, run_dir_of

#: the cross-play episodes coincide with no training or evaluation-curve episode
CROSS_PLAY_SEED_OFFSET = 3_000_017
WHOLE_POOL = "pool"


def best_response_configs(config: CrossPlayConfig, pool: OpponentPool, out: Path) -> dict[str, TrainConfig]:
    """Name -> the training config of every best response and of the whole-pool NOM agent."""
    members = list(range(len(pool))) if config.members is None else list(config.members)
    base = replace(config.train, task=config.task, progress=False)
    made = {}
    for seed in config.seeds:
        for member in members:
            name = f"m{member}-s{seed}"
            made[name] = replace(base, pool=f"{config.pool}:{member}", seed=seed,
                                 run_dir=str(out / "best_responses" / name))
        made[f"{WHOLE_POOL}-s{seed}"] = replace(base, pool=config.pool, seed=seed,
                                                run_dir=str(out / "best_responses" / f"{WHOLE_POOL}-s{seed}"))
    return made


def prepare(config: CrossPlayConfig) -> tuple[OpponentPool, Path, dict[str, TrainConfig]]:
    """Every check before anything is written: the pool, the members, each job's training config."""
    import_modules(config.imports)
    spec = get_task(config.task)
    pool = resolve_pool(spec, config.pool)
    if len(pool) < 2:
        raise VomError(f"pool {pool.name!r} has {len(pool)} member: a cross-play matrix needs at least two")
    if config.members is not None:
        pool.check_ids(torch.tensor(config.members, dtype=torch.long))
        if len(config.members) < 2:
            raise VomError(f"members must name at least two members, got {list(config.members)}")
    if config.train.variant != "nom":
        raise VomError("a best response is NOM's learner (train.variant=nom), "
                       f"got train.variant={config.train.variant}")
    out = Path(config.out) if config.out else Path("runs") / "cross_play" / f"{spec.name}-{pool.name}"
    configs = best_response_configs(config, pool, out)
    for name, train in configs.items():
        try:
            check_config(train)
        except VomError as err:
            raise VomError(f"the best responses' schedule (train.*) cannot run: {err}") from None
        refuse_changed_run(train)
    return pool, out, configs


def play_against_members(run_dir: str, pool_name: str, episodes: int, row_path: str) -> list[float]:
    """A step: the trained agent in ``run_dir`` plays ``episodes`` greedy episodes against each
    member of the whole pool; its mean return per member, written to ``row_path`` (reused if there)."""
    from vom_torchrl.train.run import restore

    path = Path(row_path)
    made_with = {"run_dir": run_dir, "pool": pool_name, "episodes": episodes}
    if path.is_file():
        row = read_manifest(path, "cross-play row")
        if row.get("made_with") == made_with:
            return row["returns"]
    config, setup = restore(run_dir)
    setup.env.close(raise_if_closed=False)
    setup.eval_env.close(raise_if_closed=False)
    pool = resolve_pool(get_task(config.task), pool_name)
    returns = returns_against_members(setup.policy, pool, config.backend, episodes,
                                      config.seed + EVAL_SEED_OFFSET + CROSS_PLAY_SEED_OFFSET, config.device)
    atomic_write_text(path, json.dumps({"made_with": made_with, "returns": returns}, indent=2) + "\n")
    torch.set_num_threads(config.threads)
    return returns


def returns_against_members(policy: TensorDictModuleBase | None, pool: OpponentPool, backend: str, episodes: int,
                            seed: int, device: str = "cpu") -> list[float]:
    """``policy``'s mean greedy return against each member, ``episodes`` episodes each, all at once
    (None: a uniformly random learner, the floor of the gap's scale)."""
    ids = [member for member in range(len(pool)) for _ in range(episodes)]
    env = make_env(pool.task, backend, len(ids), pool, seed=seed, opponent_id=ids, device=device)
    with torch.random.fork_rng():
        torch.manual_seed(seed)  # the random learner's draws, so that a second call gives its numbers
        returns = evaluate(env, policy if policy is not None else RandomPolicy(env.action_spec),
                           pool.task.episode_length, seed)
    env.close(raise_if_closed=False)
    return [returns[f"eval/return_opponent_{member}"] for member in range(len(pool))]


def gap_share(gap: float, whole_pool: float, random: float) -> float | None:
    """The modelling gap as a share of random → whole-pool NOM: the scale on which a pool's gap is
    judged. None where NOM is not above random, since then there is no scale to read it on."""
    return gap / (whole_pool - random) if whole_pool > random else None


def cross_play_matrix(rows: dict[str, list[float]], members: list[int], seeds: list[int]) -> dict:
    """The matrix over seeds, the modelling gap (mean diagonal − mean off-diagonal, with 2 s.e.
    over seeds of each seed's gap) and the whole-pool agent's row."""
    per_seed = torch.tensor([[rows[f"m{m}-s{s}"] for m in members] for s in seeds], dtype=torch.float64)
    columns = per_seed[..., members]  # [seeds, best response to m, plays member m']
    mean = columns.mean(0)
    two_se = (2 * columns.std(0) / len(seeds) ** 0.5) if len(seeds) > 1 else torch.zeros_like(mean)
    eye = torch.eye(len(members), dtype=torch.bool)
    gaps = [(c[eye].mean() - c[~eye].mean()).item() for c in columns]
    whole = torch.tensor([rows[f"{WHOLE_POOL}-s{s}"] for s in seeds], dtype=torch.float64)[:, members]
    gap, gap_err = mean_and_2se(gaps)
    diagonal, off_diagonal = mean_and_2se([c[eye].mean().item() for c in columns]), \
        mean_and_2se([c[~eye].mean().item() for c in columns])
    whole_mean = mean_and_2se(whole.mean(1).tolist())
    return {"members": members, "seeds": seeds, "mean": mean.tolist(), "two_se": two_se.tolist(),
            "per_seed": columns.tolist(), "diagonal": list(diagonal), "off_diagonal": list(off_diagonal),
            "modelling_gap": [gap, gap_err], "modelling_gap_per_seed": gaps,
            "whole_pool": {"per_member": whole.mean(0).tolist(), "return": list(whole_mean)}}


def run_cross_play(config: CrossPlayConfig) -> Path:
    """Train (or reuse) every best response, play the matrix, write it; returns ``cross_play.md``."""
    pool, out, configs = prepare(config)
    members = list(range(len(pool))) if config.members is None else list(config.members)
    logs = out / "logs"
    dirs = {name: str(run_dir_of(c)) for name, c in configs.items()}
    steps = [Step(dirs[name], "best responses", train_job, (c,), log=str(logs / f"{name}.log"), frames=c.total_frames,
                  run_dir=dirs[name]) for name, c in configs.items()]
    steps += [Step(str(out / "rows" / f"{name}.json"), "cross-play", play_against_members,
                   (dirs[name], config.pool, config.episodes, str(out / "rows" / f"{name}.json")), needs=(dirs[name],),
                   log=str(logs / f"row-{name}.log")) for name, c in configs.items()]
    executor = make_executor(executor_settings(config, out))
    with folder_lock(out, "cross-play folder"):
        atomic_write_text(out / "cross_play.yaml", OmegaConf.to_yaml(OmegaConf.structured(config)))
        record_invocation(out)  # provenance.json: the command and the commit, as a pipeline's folder has
        result = executor.run(steps, list(config.imports))
        failed = [result.outcomes[s.key] for s in steps if not result.outcomes[s.key].ok]
        if failed:
            raise StepFailed(failed)
        rows = {name: result.value(str(out / "rows" / f"{name}.json")) for name in configs}
        matrix = cross_play_matrix(rows, members, list(config.seeds))
        floor = returns_against_members(None, pool, config.train.backend, config.episodes, CROSS_PLAY_SEED_OFFSET)
        matrix["random"] = {"per_member": [floor[m] for m in members],
                            "return": sum(floor[m] for m in members) / len(members)}
        matrix["gap_share_of_random_to_whole_pool"] = gap_share(matrix["modelling_gap"][0],
                                                                matrix["whole_pool"]["return"][0],
                                                                matrix["random"]["return"])
        # the digest lets vom select-pool refuse a pool file changed since it was played
        matrix.update(task=pool.task.name, pool=pool.name, pool_digest=pool.digest(), episodes=config.episodes)
        atomic_write_text(out / "cross_play.json", json.dumps(matrix, indent=2) + "\n")
        plot_matrix(torch.tensor(matrix["mean"]), torch.tensor(matrix["two_se"]), out / "cross_play.png",
                    f"{pool.task.name}, pool {pool.name}: cross-play")
        return Path(atomic_write_text(out / "cross_play.md", cross_play_markdown(matrix)))
