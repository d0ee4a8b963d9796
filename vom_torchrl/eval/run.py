"""Play a trained run greedily against a pool, its own or another of its task, and write ``eval.json``.

The agent keeps everything it trained with (its networks, its embedding and inference networks,
which run in the env as in training); only the opponents change: other members, a member redrawn
mid-episode (``switch_prob``), another backend or seed. The return is reported per member and
overall (mean ± 2 standard errors over episodes); an agent that infers its opponent (``inference``,
``liam``, ``one_step``) also gets table 5.4's identification measures on these episodes.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

from vom_torchrl.config import load_saved_config
from vom_torchrl.envs.make_env import check_backend, make_env, resolve_pool
from vom_torchrl.errors import VomError
from vom_torchrl.eval.config import EvalConfig
from vom_torchrl.evaluation.curves import mean_and_2se
from vom_torchrl.io import atomic_write_text, read_manifest
from vom_torchrl.evaluation.identification import identification_from_rollout
from vom_torchrl.provenance import code_version, cpu_kernels
from vom_torchrl.train.run import restore
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.training.evaluate import play_greedy
from vom_torchrl.training.loop import CHECKPOINT, EVAL_SEED_OFFSET
from vom_torchrl.variants import get_variant
from vom_torchrl.tasks import get_task

#: the episodes of ``vom eval`` coincide with no training or evaluation-curve episode
EVAL_RUN_SEED_OFFSET = 4_000_037


def evaluate_run(config: EvalConfig) -> tuple[Path, dict]:
    """Every check, then the episodes; returns the path of the written ``eval.json`` and what it holds."""
    run_dir = Path(config.run_dir)
    if not (run_dir / CHECKPOINT).is_file():
        raise VomError(f"no {CHECKPOINT} in {run_dir}: give a vom train run folder or a vom run arm folder "
                       "(RUN/arms/ARM-sSEED) of a learning variant")
    trained = load_saved_config(TrainConfig(), run_dir / "config.yaml")
    spec = get_task(trained.task)
    own_pool = resolve_pool(spec, trained.pool)
    pool = resolve_pool(spec, config.pool or trained.pool)  # a pool of another task is refused here
    variant = get_variant(trained)
    if trained.variant == "oracle_id" and len(pool) != len(own_pool):
        raise VomError(f"oracle_id reads the playing member's id among its pool's {len(own_pool)}; pool "
                       f"{pool.name!r} has {len(pool)} members")
    backend = config.backend or trained.backend
    check_backend(backend)
    seed = trained.seed if config.seed is None else config.seed
    _, setup = restore(run_dir)
    setup.env.close(raise_if_closed=False)
    setup.eval_env.close(raise_if_closed=False)
    ids = [member for member in range(len(pool)) for _ in range(config.episodes)]
    env = make_env(pool.task, backend, len(ids), pool, seed=seed, opponent_id=ids, device=trained.device,
                   switch_prob=config.switch_prob)
    for transform in setup.env_transforms():
        env.append_transform(transform)
    rollout = play_greedy(env, setup.policy, pool.task.episode_length,
                          seed + EVAL_SEED_OFFSET + EVAL_RUN_SEED_OFFSET).cpu()
    env.close(raise_if_closed=False)
    returns = rollout["next", setup.reward_key].sum(1).flatten(1).mean(-1)
    first = rollout["opponent_id"][:, 0].flatten()  # the member each episode started with
    result = {
        **asdict(config), "run_dir": str(run_dir), "task": pool.task.name, "variant": trained.variant,
        "trained_pool": own_pool.name, "pool": pool.name, "members": len(pool), "backend": backend, "seed": seed,
        "return": list(mean_and_2se(returns.tolist())),
        "per_member": {str(m): list(mean_and_2se(returns[first == m].tolist())) for m in range(len(pool))},
        "code": code_version(), "kernels": cpu_kernels(), "made_with": asdict(config),
    }
    if variant.identifies:
        found = identification_from_rollout(rollout, len(pool), seed, *variant.identification_keys)
        result["identification"] = {"cluster_agreement": found.accuracy, "true_id_accuracy": found.true_id_accuracy}
    out = Path(config.out) if config.out else run_dir / "eval.json"
    atomic_write_text(out, json.dumps(result, indent=2) + "\n")
    return out, result


def eval_job(config: EvalConfig) -> dict:
    """``vom run``'s step (``eval_pools``, ``holdout``): :func:`evaluate_run`, unless ``config.out``
    holds an evaluation made with this very config (a resumed pipeline plays nothing again)."""
    out = Path(config.out or Path(config.run_dir) / "eval.json")
    if out.is_file():
        made = read_manifest(out, "evaluation")
        if made.get("made_with") == asdict(config):
            return made
    return evaluate_run(config)[1]


def summary(result: dict) -> str:
    """One screen: the return overall and per member, and the identification measures."""
    mean, err = result["return"]
    lines = [f"{result['variant']} trained against `{result['trained_pool']}`, played against `{result['pool']}` "
             f"({result['episodes']} greedy episodes per member, switch_prob {result['switch_prob']}, "
             f"{result['backend']}, seed {result['seed']}):",
             f"  return {mean:.2f} ± {err:.2f} (2 s.e.)"]
    lines += [f"  member {m}: {m_mean:.2f} ± {m_err:.2f}" for m, (m_mean, m_err) in result["per_member"].items()]
    found = result.get("identification")
    if found:
        agreement = found["cluster_agreement"]
        lines.append(f"  identification: true-id accuracy {found['true_id_accuracy']:.1%}"
                     + ("" if agreement is None else f", agreement with the embedding's clusters {agreement:.1%}"))
    return "\n".join(lines) + "\n"
