"""Where the inference arm's wall clock goes, beside NOM's, on one recipe's train section.

On the thesis's protocol an inference run takes several times a NOM run of the same recipe. This
script splits that cost into the pieces each arm pays, in one process and at ``--threads``:

* **policy update**: the policy learner's ``Learner.update`` (TD3); for the inference arm it
  includes relabelling the sampled episodes (``InferenceContext``: ``z ~ q_psi`` at each step and
  ``z' ~ q_psi'`` at the next, two LSTM passes without gradient);
* **relabel alone**: that relabelling, without the TD3 update;
* **inference update**: the inference learner's update (KL to the embedding over whole episodes,
  one LSTM pass with its backward);
* **collection step**: one env step of ``num_envs`` sub-environments with the arm's policy and
  env transforms (the inference arm runs the VAE encoder and the inference network in the env);
* **raw LSTM**: ``torch.nn.LSTM`` alone on the shapes the arm runs, the maths under the rest.

The learners' replays are filled with random play first; every contender takes turns with the
others, call by call, so that other load on the machine slows them alike. The opponent model is a
VAE trained for a few steps only: its weights change no cost measured here. Per 1M-frame run the
table also gives what the recipe's schedule multiplies these by (updates, collection steps).

Example::

    python benchmarks/inference_cost.py --recipe recipes/thesis.yaml
"""

from __future__ import annotations

import argparse
import itertools
import logging
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path

import torch
from torchrl.collectors import Collector
from torchrl.envs.utils import RandomPolicy

from vom_torchrl.envs.make_env import resolve_pool
from vom_torchrl.opponent_models.config import OpponentModelConfig
from vom_torchrl.opponent_models.store import save_opponent_model
from vom_torchrl.opponent_models.train import train_opponent_model
from vom_torchrl.pipeline.config import pipeline_config
from vom_torchrl.pipeline.run import arm_config
from vom_torchrl.pipeline.stages import dataset_stage
from vom_torchrl.tasks import get_task
from vom_torchrl.train.run import learner_setup
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.training.learner import Learner
from vom_torchrl.training.loop import Setup


def train_config(recipe: Path, task: str) -> TrainConfig:
    """NOM's train config for ``task`` as ``vom run --config RECIPE`` resolves it: the recipe layered
    on the embedded default, against the recipe's pool (a recipe's train section alone would miss
    the default's schedule)."""
    config = pipeline_config(recipe, [f"task={task}"])
    return replace(arm_config(config, "nom"), task=get_task(config.task).name, pool=config.pool, progress=False)


def small_vae(folder: Path, config: TrainConfig) -> Path:
    """A VAE of the recipe's sizes for the task's pool, trained a few steps (costs do not depend on it)."""
    pool = resolve_pool(get_task(config.task), config.pool)
    dataset = dataset_stage(folder, pool, config.backend, 8, 0.25)
    model = OpponentModelConfig(steps=5, log_every=5)
    return save_opponent_model(folder / "vae", train_opponent_model(dataset, model), dataset, model)


def filled(setup: Setup, frames: int) -> Setup:
    """``setup`` with every learner's replay holding ``frames`` frames of random play."""
    collector = Collector(setup.env, RandomPolicy(setup.env.full_action_spec), frames_per_batch=frames,
                          total_frames=frames)
    for batch in collector:
        for learner in setup.learners:
            learner.store(batch)
    collector.shutdown(close_env=False)
    return setup


def stepper(setup: Setup) -> Callable[[], object]:
    """One collection step of the arm's env with its policy, exploring, without gradient."""
    env = setup.env
    state = {"td": env.reset()}

    def step() -> None:
        with torch.no_grad():
            td = setup.policy(state["td"])
            _, state["td"] = env.step_and_maybe_reset(td)

    return step


def updating(learner: Learner) -> Callable[[], object]:
    """One update of ``learner`` on a sample of its replay, numbered on from the last."""
    numbers = itertools.count()
    return lambda: learner.update(next(numbers))


def interleaved_ms(calls: Sequence[Callable[[], object]], rounds: int, warmup: int) -> list[float]:
    """Each call's mean milliseconds, taking turns call by call after ``warmup`` untimed rounds."""
    for _ in range(warmup):
        for call in calls:
            call()
    spent = [0.0] * len(calls)
    for _ in range(rounds):
        for k, call in enumerate(calls):
            start = time.perf_counter()
            call()
            spent[k] += time.perf_counter() - start
    return [1000 * s / rounds for s in spent]


def raw_lstm_calls(width: int, batch_episodes: int, seq_len: int, num_envs: int) -> list[Callable[[], object]]:
    """``torch.nn.LSTM(width)`` on a relabel's sequences (no gradient), on the KL's (with its
    backward) and on one collection step of every sub-environment (no gradient)."""
    lstm = torch.nn.LSTM(width, width, batch_first=True)
    sequences, step = torch.randn(batch_episodes, seq_len + 1, width), torch.randn(num_envs, 1, width)

    def no_grad(x: torch.Tensor) -> Callable[[], object]:
        def call() -> None:
            with torch.no_grad():
                lstm(x)
        return call

    def with_backward() -> None:
        lstm(sequences[:, :-1])[0].sum().backward()

    return [no_grad(sequences), with_backward, no_grad(step)]


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--recipe", type=Path, default=Path("recipes/thesis.yaml"))
    parser.add_argument("--task", default="speaker_listener")
    parser.add_argument("--rounds", type=int, default=60, help="timed calls of each contender")
    parser.add_argument("--warmup", type=int, default=5, help="untimed calls of each contender first")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--run-frames", type=int, default=1_000_000, help="the run the per-run column is for")
    args = parser.parse_args(argv)
    if not args.recipe.is_file():
        parser.error(f"recipe not found: {args.recipe}")
    torch.set_num_threads(args.threads)
    logging.getLogger("torchrl").setLevel(logging.WARNING)

    with tempfile.TemporaryDirectory() as tmp:
        base = train_config(args.recipe, args.task)
        base = replace(base, opponent_model=str(small_vae(Path(tmp), base)))
        print(f"{args.task}: NOM and inference setups, replays filled with random play", file=sys.stderr)
        spec = get_task(args.task)
        fill = max(base.batch_size, spec.episode_length) * base.num_envs
        nom = filled(learner_setup(replace(base, variant="nom", run_dir=f"{tmp}/nom")), fill)
        inference = filled(learner_setup(replace(base, variant="inference", run_dir=f"{tmp}/inference")), fill)
        torch.set_num_threads(args.threads)
        policy, aux = inference.learners
        network = aux.loss.inference_network
        width = next(m for m in network.modules() if isinstance(m, torch.nn.LSTM)).hidden_size
        episodes = policy.replay.num_sequences
        updates = args.run_frames // base.frames_per_batch * base.updates_per_batch
        steps = args.run_frames // base.num_envs
        lstm_relabel, lstm_kl, lstm_step = raw_lstm_calls(width, episodes, spec.episode_length, base.num_envs)
        # (piece, call, calls per run): the relabel runs two passes (psi and psi') per update
        pieces = [
            ("NOM policy update", updating(nom.learner), updates),
            ("inference policy update (relabel included)", updating(policy), updates),
            ("relabel alone", lambda: policy.prepare(policy.replay.sample()), updates),
            ("inference network update", updating(aux), updates),
            ("NOM collection step", stepper(nom), steps),
            ("inference collection step", stepper(inference), steps),
            (f"raw LSTM({width}) relabel pass [{episodes}, {spec.episode_length + 1}]", lstm_relabel, 2 * updates),
            (f"raw LSTM({width}) KL pass + backward [{episodes}, {spec.episode_length}]", lstm_kl, updates),
            (f"raw LSTM({width}) collection step [{base.num_envs}, 1]", lstm_step, steps),
        ]
        print(f"{args.rounds} calls each, taking turns, after {args.warmup} untimed", file=sys.stderr)
        ms = dict(zip((name for name, _, _ in pieces), interleaved_ms([call for _, call, _ in pieces], args.rounds,
                                                                     args.warmup)))
        for setup in (nom, inference):
            setup.env.close(raise_if_closed=False)
            setup.eval_env.close(raise_if_closed=False)

    print("| piece | ms per call | calls per run | s per run |")
    print("|---|---:|---:|---:|")
    for name, _, count in pieces:
        print(f"| {name} | {ms[name]:.2f} | {count:,} | {ms[name] * count / 1000:,.0f} |")
    nom_s = (ms["NOM policy update"] * updates + ms["NOM collection step"] * steps) / 1000
    inference_s = ((ms["inference policy update (relabel included)"] + ms["inference network update"]) * updates
                   + ms["inference collection step"] * steps) / 1000
    print()
    print(f"Recipe {args.recipe} ({args.task}, {base.num_envs} sub-environments, {base.updates_per_batch} updates "
          f"per {base.frames_per_batch} frames, batch {base.batch_size}), torch threads {args.threads}; a "
          f"{args.run_frames:,}-frame run without evaluation: NOM {nom_s:,.0f} s, inference {inference_s:,.0f} s.")
    print(f"summary: inference/nom={inference_s / nom_s:.2f}")


if __name__ == "__main__":
    main()
