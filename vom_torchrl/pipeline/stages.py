"""The stages of ``vom run``: each writes its outputs atomically into the run folder and, run again,
reuses what is already there, so a killed pipeline resumes where it stopped.

1. :func:`dataset_stage`: the opponents' trajectories against the task's reference learner;
2. :func:`model_stage`: an embedding network (VAE or Grover's) trained on them;
3. :func:`train_job`: one arm x seed;
4. :func:`identify`: table 5.4 with one inference agent;
   :func:`iicr_against_agent`: table 5.3 on opponent trajectories against one trained agent.

Each is a step of the pipeline's graph (:mod:`vom_torchrl.pipeline.steps`), run by an executor
wherever it runs; the driver reads the files back for the report.
"""

from __future__ import annotations

import json
import logging
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase

from vom_torchrl.config import load_saved_config
from vom_torchrl.data.opponent_dataset import OpponentDataset, collect_opponent_dataset
from vom_torchrl.envs.make_env import learner_env
from vom_torchrl.errors import VomError
from vom_torchrl.evaluation.identification import Identification, identification_from_rollout
from vom_torchrl.evaluation.metrics import iicr
from vom_torchrl.io import atomic_write_text, read_manifest
from vom_torchrl.opponent_models.config import OpponentModelConfig
from vom_torchrl.opponent_models.store import load_opponent_model, save_opponent_model
from vom_torchrl.opponent_models.train import embed_last_step, train_opponent_model
from vom_torchrl.opponents.pool import OpponentPool
from vom_torchrl.opponents.reference import reference_learner, reference_name
from vom_torchrl.tasks import TaskSpec
from vom_torchrl.training.checkpoint import identity_changes, run_identity
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.training.loop import run_dir_of
from vom_torchrl.variants import Variant, get_variant

DATASET = "dataset"

# ---------------------------------------------------------------------------- stages 1-2 reused
def dataset_settings(pool: OpponentPool, backend: str, episodes: int, held_out_fraction: float,
                     seed: int = 0) -> dict[str, Any]:
    """What makes stage 1's dataset, by the pipeline's key names; the pool by its digest."""
    return {"pool": pool.name, "pool_digest": pool.digest(), "train.backend": backend,
            "dataset_episodes": episodes, "held_out_fraction": held_out_fraction, "seed": seed}


def model_settings(config: OpponentModelConfig) -> dict[str, Any]:
    """What makes one of stage 2's embedding networks (every key but how often it logs)."""
    return {f"opponent_model.{k}": v for k, v in asdict(config).items() if k != "log_every"}


def refuse_changed_stages(out: Path, dataset: dict[str, Any], models: dict[str, dict[str, Any]]) -> None:
    """Stop, before anything is written, if the dataset or an embedding network (by name) already
    in ``out`` was made with other settings than these: reusing it would report another
    experiment. A damaged manifest is refused here too."""
    files = [(out / f"{DATASET}.json", "opponent dataset", dataset),
             *((out / "models" / f"{name}.json", "opponent model", wanted) for name, wanted in models.items())]
    for path, what, wanted in files:
        if not path.exists():
            continue
        changed = identity_changes(read_manifest(path, what).get("made_with", {}), wanted)
        if changed:
            raise VomError(f"{path.with_suffix('.safetensors')} was made with other settings ("
                           + "; ".join(f"{k}: {a!r} -> {b!r}" for k, (a, b) in sorted(changed.items()))
                           + "): give the pipeline another out= or delete that file")


# ------------------------------------------------------------------------------------- stage 1
def dataset_stage(out: Path, pool: OpponentPool, backend: str, episodes: int, held_out_fraction: float,
                  seed: int = 0) -> OpponentDataset:
    """``episodes`` greedy episodes per member against :func:`reference_learner`; the dataset
    already in ``out`` if there is one (checked by :func:`refuse_changed_stages`)."""
    path = out / f"{DATASET}.safetensors"
    if path.is_file():
        return OpponentDataset.load(path, pool.task, pool.name)
    learner = reference_learner(pool)

    def factory(num_envs: int, ids: list[int], env_seed: int):
        return learner_env(pool.task, backend, num_envs, pool, env_seed, torch.device("cpu"), opponent_id=ids)

    dataset = collect_opponent_dataset(factory, pool.task, pool.name, len(pool), episodes, learner,
                                       reference_name(learner), held_out_fraction, seed)
    dataset = replace(dataset, made_with=dataset_settings(pool, backend, episodes, held_out_fraction, seed))
    dataset.save(path)
    return dataset


def dataset_job(out: Path, pool: OpponentPool, backend: str, episodes: int, held_out_fraction: float) -> None:
    """Stage 1 as a step: the dataset is its file, which the driver reads back."""
    dataset_stage(out, pool, backend, episodes, held_out_fraction)


# ------------------------------------------------------------------------------------- stage 2
def model_name(kind: str, seed: int | None) -> str:
    """``vae`` for the one model every arm shares; ``vae-s1`` for the model of learner seed 1."""
    return kind if seed is None else f"{kind}-s{seed}"


@dataclass
class ModelSummary:
    """What the report needs of one embedding network (keyed by its :func:`model_name`)."""

    kind: str
    seed: int
    iicr_held_out: float
    held_out_embeddings: torch.Tensor  # [N, z] last-step embeddings of the held-out episodes
    held_out_labels: torch.Tensor  # [N]


def model_job(out: Path, task: TaskSpec, pool: str, config: OpponentModelConfig, name: str) -> None:
    """Stage 2 as a step: train the ``config.kind`` embedding network as ``models/NAME`` on the
    dataset in ``out``, unless it is there already."""
    path = out / "models" / f"{name}.safetensors"
    if path.is_file():
        return
    dataset = OpponentDataset.load(out / f"{DATASET}.safetensors", task, pool)
    model = train_opponent_model(dataset, config, progress=False)
    save_opponent_model(path, model, dataset, config, model_settings(config))
    history = "".join(json.dumps(row) + "\n" for row in model.history)
    atomic_write_text(path.with_suffix(".history.jsonl"), history)


def model_stage(out: Path, dataset: OpponentDataset, config: OpponentModelConfig, name: str) -> ModelSummary:
    """The embedding network ``models/NAME`` (made by :func:`model_job`) measured on the held-out episodes."""
    encoder, manifest = load_opponent_model(out / "models" / f"{name}.safetensors", dataset.task, dataset.pool)
    _, held_out = dataset.split()
    return ModelSummary(config.kind, config.seed, manifest["iicr_held_out"],
                        embed_last_step(encoder, held_out, config.kind), held_out["opponent_id"][:, 0, 0])


# ------------------------------------------------------------------------------------- stage 3
@dataclass(frozen=True)
class Job:
    arm: str
    seed: int
    config: TrainConfig
    variant: Variant  # config.variant with its settings, resolved once
    model: str | None = None  # the name of the embedding network it plays with (models/NAME)

    @property
    def name(self) -> str:
        return f"{self.arm}-s{self.seed}"

    @property
    def run_dir(self) -> str:
        """Its run folder, which the pipeline always sets (``arms/ARM-sSEED``)."""
        assert self.config.run_dir is not None, "a pipeline job's config names its run folder"
        return self.config.run_dir


def train_job(config: TrainConfig) -> dict:
    """One arm x seed (a step): resumed if a checkpoint is there, skipped if finished."""
    from vom_torchrl.train.run import train
    from vom_torchrl.training.loop import CHECKPOINT, read_result, spent_budget

    logging.getLogger("torchrl").setLevel(logging.WARNING)  # a storage notice per replay would drown the bar

    run_dir = run_dir_of(config)
    done = read_result(run_dir)
    if done is not None and spent_budget(done, config):
        return done
    train(config, resume=(run_dir / CHECKPOINT).is_file())
    finished = read_result(run_dir)
    assert finished is not None, "train writes result.json as it ends"
    return finished


def refuse_changed_run(config: TrainConfig) -> None:
    """Stop before anything runs if ``config.run_dir`` holds a run of other settings."""
    changed = changed_settings(config)
    if changed:
        raise VomError(f"{config.run_dir} holds a run trained with other settings ("
                       + "; ".join(f"{k}: {a!r} -> {b!r}" for k, (a, b) in changed.items())
                       + "): give the pipeline another out= or delete that folder")


def changed_settings(config: TrainConfig) -> dict[str, tuple]:
    """The settings in which the run already in ``config.run_dir`` differs from ``config``, as
    ``key: (then, now)``; reusing such a run would report numbers of another experiment.

    The rule is the checkpoint's (:func:`run_identity`), without the opponent model, whose path the
    pipeline sets and whose weights are compared by digest when the run resumes; a budget may grow
    (the run resumes) but not shrink.
    """
    saved_path = run_dir_of(config) / "config.yaml"
    if not saved_path.is_file():
        return {}
    then = load_saved_config(TrainConfig(), saved_path)
    changed = identity_changes(run_identity(then, None, digest=False), run_identity(config, None, digest=False))
    if config.total_frames < then.total_frames:
        changed["total_frames"] = (then.total_frames, config.total_frames)
    return changed


# ------------------------------------------------------------------------------------- stage 4
def greedy_rollout(run_dir: Path, episodes: int, seed_offset: int) -> tuple[TensorDictBase, int]:
    """``[episodes, T]`` greedy episodes of the trained agent in ``run_dir`` (one per sub-environment
    of its evaluation env, opponents spread evenly), seeded apart from the evaluation curve's by
    ``seed_offset``; and the run's seed."""
    from vom_torchrl.train.run import restore
    from vom_torchrl.training.evaluate import play_greedy
    from vom_torchrl.training.loop import EVAL_SEED_OFFSET

    config, setup = restore(run_dir, eval_episodes=episodes)
    setup.env.close(raise_if_closed=False)
    rollout = play_greedy(setup.eval_env, setup.policy, setup.episode_length,
                          config.seed + EVAL_SEED_OFFSET + seed_offset)
    setup.eval_env.close(raise_if_closed=False)
    torch.set_num_threads(config.threads)
    return rollout.cpu(), config.seed  # k-means, the IICR and the figures read it on the CPU


def identify(run_dir: Path, episodes: int, pool_size: int) -> Identification:
    """Table 5.4: the inference agent plays ``episodes`` greedy episodes, opponents spread evenly;
    k-means (k = pool size) on the embeddings says how often the inference embedding lands in the
    cluster of the true one, and, clusters matched to members, how often it names the member."""
    variant = get_variant(load_saved_config(TrainConfig(), run_dir / "config.yaml"))
    rollout, seed = greedy_rollout(run_dir, episodes, seed_offset=1)  # not the curve's evaluation episodes
    return identification_from_rollout(rollout, pool_size, seed, *variant.identification_keys)


#: the seed of the embedding samples drawn for the IICR, apart from every training stream
IICR_SAMPLE_SEED = 5_003


@dataclass
class AgainstAgent:
    """Table 5.3 as the thesis measured it: the opponents' trajectories against a trained agent
    (not the reference learner the embedding network trained against), never seen in training."""

    iicr_sample: float  # on a sample z ~ N(loc, scale) of each episode's last step (figure 5.2)
    iicr_mean: float  # on the last step's mean, as the held-out column reads it
    samples: torch.Tensor  # [N, z]
    labels: torch.Tensor  # [N]


def iicr_against_agent(run_dir: Path, episodes: int) -> AgainstAgent:
    """The trained agent in ``run_dir`` plays ``episodes`` greedy episodes, opponents spread evenly;
    its env's embedding network embeds the opponents as they play it."""
    rollout, seed = greedy_rollout(run_dir, episodes, seed_offset=2)  # neither the curve's nor table 5.4's
    return iicr_from_rollout(rollout, seed)


def iicr_from_rollout(rollout: TensorDictBase, seed: int) -> AgainstAgent:
    """Eq. 5.3 on ``[episodes, T]`` rollouts, at each episode's last step (``("next", ...)`` at
    ``t = T - 1``), on one seeded sample of the embedding distribution and on its mean."""
    last = rollout[:, -1]["next"]
    loc, scale = last["embedding", "loc"], last["embedding", "scale"]
    generator = torch.Generator().manual_seed(IICR_SAMPLE_SEED + seed)
    samples = loc + scale * torch.randn(loc.shape, generator=generator)
    labels = rollout[:, 0]["opponent_id"].flatten()
    return AgainstAgent(iicr(samples, labels), iicr(loc, labels), samples, labels)
