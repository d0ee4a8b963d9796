"""The training loop: every recipe on every task and backend, logging, kill + resume, bad input."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from tests.training.conftest import TINY
from vom_torchrl.config import load_config
from vom_torchrl.errors import VomError
from vom_torchrl.objectives import GumbelTD3Loss
from vom_torchrl.train.run import resolve, train
from vom_torchrl.training.checkpoint import load_checkpoint
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.training.logger import metric_series, read_metrics
from vom_torchrl.training.loop import CHECKPOINT

#: integration checks: training runs, killed, resumed and replayed; `pytest -m "not slow"` leaves them out
pytestmark = pytest.mark.slow

RECIPES = Path(__file__).parents[2] / "recipes"


@pytest.mark.parametrize("backend", ["mpe2", "vmas"])
@pytest.mark.parametrize("variant", ["nom", "oracle_id"])
def test_recipes_run_on_every_task(variant: str, backend: str, task: str, tmp_path: Path) -> None:
    overrides = [f"{k}={v}" for k, v in {**TINY, "total_frames": 100, "warmup_frames": 50,
                                          "checkpoint_every": 100, "eval_every": 100}.items()]
    config = load_config(TrainConfig(), RECIPES / f"{variant}.yaml",
                         [*overrides, f"task={task}", f"backend={backend}", f"run_dir={tmp_path}"])
    assert config.variant == variant
    result = train(config)
    assert result.frames == 100 and result.updates == 2 * 4  # two batches, both past warmup
    assert set(result.final_eval) >= {"eval/return_mean", "eval/return_opponent_4"}


def test_recipes_build_on_nom_by_changing_the_wiring() -> None:
    base = load_config(TrainConfig(), RECIPES / "nom.yaml")
    warm = {"warm_start_episodes": 10_000, "warm_start_updates": 10_000}

    def inference() -> dict:
        return {"variant": "inference", "variant_settings": {"inference": {
            "inputs": ["observation", "action", "reward"], "actor_input": "embedding", "critic_input": "inference",
            "depth": 4, "width": 200, "target_network": True, "lr": 1e-4, "grad_clip": 0.2, "batch_episodes": None,
            "update_every": 1, **warm}}}

    expected = {
        "oracle_id.yaml": {"variant": "oracle_id"},
        "random.yaml": {"variant": "random"},
        "discrete_sac.yaml": {"learner": "discrete_sac"},
        "tom.yaml": {"variant": "tom"},
        "grover.yaml": {"variant": "grover"},
        "inference.yaml": inference(),
    }
    for name, changes in expected.items():
        recipe = load_config(TrainConfig(), RECIPES / name)
        differs = {k: v for k, v in vars(recipe).items() if v != getattr(base, k)}
        assert differs == changes, name


def test_recipe_base_errors(tmp_path: Path) -> None:
    (tmp_path / "a.yaml").write_text("base: b.yaml\n")
    (tmp_path / "b.yaml").write_text("base: a.yaml\n")
    with pytest.raises(VomError, match="builds on itself"):
        load_config(TrainConfig(), tmp_path / "a.yaml")
    (tmp_path / "c.yaml").write_text("base: missing.yaml\n")
    with pytest.raises(VomError, match="recipe not found: .*missing.yaml"):
        load_config(TrainConfig(), tmp_path / "c.yaml")


def test_metrics_and_checkpoint(tiny) -> None:
    from vom_torchrl.training.checkpoint import run_identity

    config = tiny(variant="oracle_id")
    result = train(config)
    frames, returns = metric_series(result.run_dir / "metrics.csv", "eval/return_mean")
    assert frames == [0, 200, 400]
    names = {r["metric"] for r in read_metrics(result.run_dir / "metrics.csv")}
    assert {"train/loss_actor", "train/loss_qvalue", "train/reward", "timers/frames_per_second"} <= names
    _, clock = metric_series(result.run_dir / "metrics.csv", "timers/wall_clock_s")
    _, evaluating = metric_series(result.run_dir / "metrics.csv", "timers/eval_s")
    assert clock == sorted(clock) and 0 < evaluating[-1] < clock[-1] <= result.wall_clock_s
    state = load_checkpoint(result.run_dir / CHECKPOINT, run_identity(config, resolve(config).pool))
    assert state["frames"] == 400 and state["updates"] == result.updates
    assert (result.run_dir / "config.yaml").read_text().count("variant: oracle_id") == 1


def test_wandb_offline(tiny, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("WANDB_SILENT", "true")
    result = train(tiny(total_frames=200, wandb=True))
    assert list((result.run_dir / "wandb").glob("offline-run-*"))


def _params(run_dir: Path) -> dict[str, torch.Tensor]:
    return torch.load(run_dir / CHECKPOINT, weights_only=True)["learners"]["policy"]["loss"]


def test_killed_run_resumes_to_the_same_parameters(tiny, tmp_path: Path) -> None:
    reference = train(tiny(total_frames=1000, run_dir=str(tmp_path / "reference")))
    config = tiny(total_frames=1000, run_dir=str(tmp_path / "killed"))
    args = [f"{k}={v}" for k, v in vars(config).items() if v is not None]
    proc = subprocess.Popen([sys.executable, "-m", "vom_torchrl.cli", "train", *args],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    checkpoint = Path(config.run_dir) / CHECKPOINT
    deadline = time.monotonic() + 120
    while not checkpoint.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    killed_at = torch.load(checkpoint, weights_only=True)["frames"]
    assert killed_at < 1000, "the run finished before it could be killed"
    resumed = train(config, resume=True)
    assert resumed.frames == reference.frames and resumed.updates == reference.updates
    a, b = _params(reference.run_dir), _params(resumed.run_dir)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)

    def untimed(run_dir: Path) -> list[dict[str, str]]:
        return [r for r in read_metrics(run_dir / "metrics.csv") if not r["metric"].startswith("timers/")]

    assert untimed(reference.run_dir) == untimed(resumed.run_dir)


class _Clock:
    """A stand-in for ``time`` in the loop: each reading is one second later, so a time limit
    stops after a number of batches that does not depend on the machine."""

    def __init__(self) -> None:
        self.now = 0.0

    def perf_counter(self) -> float:
        self.now += 1.0
        return self.now


def test_time_limit_ends_the_run_on_an_evaluation_and_a_longer_one_resumes_it(
        tiny, monkeypatch: pytest.MonkeyPatch) -> None:
    from vom_torchrl.pipeline.stages import train_job
    from vom_torchrl.training import loop
    from vom_torchrl.training.checkpoint import run_identity

    monkeypatch.setattr(loop, "time", _Clock())
    config = tiny(variant="oracle_id", total_frames=2_000, time_limit_s=40.0, eval_every=1_000)
    stopped = train(config)
    assert 0 < stopped.frames < config.total_frames and stopped.frames % config.frames_per_batch == 0
    assert stopped.wall_clock_s - stopped.eval_s >= config.time_limit_s
    frames, returns = metric_series(stopped.run_dir / "metrics.csv", "eval/return_mean")
    assert frames[-1] == stopped.frames and stopped.final_eval["eval/return_mean"] == pytest.approx(returns[-1])
    assert train_job(config)["frames"] == stopped.frames  # finished: the pipeline does not resume it
    state = load_checkpoint(stopped.run_dir / CHECKPOINT, run_identity(config, resolve(config).pool))
    assert state["frames"] == stopped.frames

    longer = train_job(replace(config, time_limit_s=80.0))  # a grown budget resumes the run
    assert stopped.frames < longer["frames"] < config.total_frames


def test_a_time_limit_spent_before_the_first_batch_still_ends_on_a_checkpoint(
        tiny, monkeypatch: pytest.MonkeyPatch) -> None:
    """A warm start (the inference network's) may spend the whole limit; the run still collects
    one batch, so the stages after it (identification) find a checkpoint and an evaluation."""
    from vom_torchrl.training import loop

    monkeypatch.setattr(loop, "time", _Clock())
    config = tiny(variant="oracle_id", total_frames=2_000, time_limit_s=1.0)
    stopped = train(config)
    assert stopped.frames == config.frames_per_batch
    assert (stopped.run_dir / CHECKPOINT).is_file()
    frames, _ = metric_series(stopped.run_dir / "metrics.csv", "eval/return_mean")
    assert frames[-1] == stopped.frames


def test_resume_refuses_another_run(tiny, tmp_path: Path) -> None:
    train(tiny(total_frames=200))
    with pytest.raises(VomError, match="task='speaker_listener' \\(this run: 'spread'\\)"):
        train(tiny(task="spread"), resume=True)
    with pytest.raises(VomError, match="variant='nom' \\(this run: 'oracle_id'\\)"):
        train(tiny(variant="oracle_id"), resume=True)
    with pytest.raises(VomError, match="already holds a run: pass --resume"):
        train(tiny())
    with pytest.raises(VomError, match="checkpoint not found"):
        train(tiny(run_dir=str(tmp_path / "empty")), resume=True)
    assert not (tmp_path / "empty").exists()  # refused before the lock made the folder


def test_resume_refuses_a_pool_changed_at_the_same_path(tiny, tmp_path: Path) -> None:
    """The pool is part of the run by what its members do, not by its file name."""
    from vom_torchrl.opponents.pool import OpponentPool
    from vom_torchrl.tasks import get_task

    pool = OpponentPool.shipped(get_task("speaker_listener"))
    manifest = pool.save(tmp_path / "pools")
    train(tiny(total_frames=200, pool=str(manifest)))
    renamed = OpponentPool.load(manifest, pool.task)
    renamed.name = "moved"
    train(tiny(total_frames=300, pool=str(renamed.save(tmp_path / "elsewhere"))), resume=True)  # same members
    changed = OpponentPool(pool.task, pool.kind, {"code": pool.params["code"].roll(1, 0)}, pool.members,
                           pool.command, name=pool.name)
    changed.save(tmp_path / "pools")
    with pytest.raises(VomError, match="belongs to another run: pool='sha256:"):
        train(tiny(total_frames=400, pool=str(manifest)), resume=True)


def test_one_identity_rule_for_resume_and_for_the_pipeline(tiny, capsys: pytest.CaptureFixture[str]) -> None:
    """A learning setting changed on resume is refused by name; the learning rates and clipping
    may change and are applied (the restored optimisers take the new rate) and printed. The
    pipeline's folder check applies the same identity, strictly: a reused finished
    run of another learning rate would report another experiment."""
    import torch

    from vom_torchrl.pipeline.stages import changed_settings
    from vom_torchrl.training.loop import CHECKPOINT

    train(tiny(total_frames=200))
    for key, value in (("gamma", 0.5), ("batch_size", 16), ("depth", 3)):
        with pytest.raises(VomError, match=f"belongs to another run: {key}="):
            train(tiny(total_frames=400, **{key: value}), resume=True)
        assert set(changed_settings(tiny(**{key: value}))) == {key}
    assert changed_settings(tiny(total_frames=400, progress=True, imports=["vom_torchrl.keys"])) == {}
    assert set(changed_settings(tiny(checkpoint_every=100, threads=2))) == {"checkpoint_every", "threads"}
    assert set(changed_settings(tiny(total_frames=100))) == {"total_frames"}  # a budget may not shrink
    assert set(changed_settings(tiny(lr_actor=5e-5))) == {"lr_actor"}
    resumed = train(tiny(total_frames=400, lr_actor=5e-5, grad_clip=0.1), resume=True)
    assert resumed.frames == 400
    assert "with lr_actor 0.0001 -> 5e-05" in capsys.readouterr().err
    state = torch.load(resumed.run_dir / CHECKPOINT, weights_only=True)
    assert state["learners"]["policy"]["optimisers"]["actor"]["param_groups"][0]["lr"] == 5e-5
    assert state["learners"]["policy"]["optimisers"]["critic"]["param_groups"][0]["lr"] == 1e-3


def test_one_writer_per_run_folder(tiny, tmp_path: Path) -> None:
    """The run folder's lock: a second writer is refused naming the holder, the lock dies with its
    holder, and a temp file a killed write left behind is removed at the next start."""
    import os

    from vom_torchrl.io import folder_lock

    config = tiny(total_frames=100)
    with folder_lock(config.run_dir, "run folder"):
        with pytest.raises(VomError, match=f"run folder .* is in use by another process \\(pid {os.getpid()}\\)"):
            train(config)
    stale = Path(config.run_dir) / ".checkpoint.pt.abc.tmp"
    stale.write_bytes(b"x" * 100)
    train(config)  # the lock was released with its holder's block
    assert not stale.exists()

def test_non_finite_loss_stops_and_keeps_the_last_checkpoint(tiny, monkeypatch: pytest.MonkeyPatch) -> None:
    config = tiny(total_frames=600)
    calls = {"n": 0}
    forward = GumbelTD3Loss.forward

    def poisoned(self, td):
        calls["n"] += 1
        out = forward(self, td)
        if calls["n"] > 30:  # past the first checkpoint (200 frames: 16 updates)
            out["loss_qvalue"] = out["loss_qvalue"] * float("nan")
        return out

    monkeypatch.setattr(GumbelTD3Loss, "forward", poisoned)
    with pytest.raises(VomError, match="non-finite loss_qvalue .* the last good checkpoint is kept"):
        train(config)
    from vom_torchrl.training.checkpoint import run_identity

    state = load_checkpoint(Path(config.run_dir) / CHECKPOINT, run_identity(config, resolve(config).pool))
    assert state["frames"] == 400
    assert all(torch.isfinite(v).all() for v in state["learners"]["policy"]["loss"].values() if v.is_floating_point())


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (dict(batch_size=5000), "batch_size 5000 is larger than the replay holds"),
        (dict(updates_per_batch=0), "updates_per_batch must be at least 1, got 0"),
        (dict(time_limit_s=0.0), "time_limit_s must be"),
        (dict(frames_per_batch=45), "must be a multiple of num_envs"),
        (dict(checkpoint_every=120), "must be a multiple of frames_per_batch"),
        (dict(variant="lola"), "unknown variant 'lola'"),
        (dict(task="chess"), "unknown task 'chess'"),
        (dict(backend="gym"), "unknown backend 'gym'"),
    ],
)
def test_bad_config(tiny, overrides: dict, message: str) -> None:
    with pytest.raises(VomError, match=message):
        train(tiny(**overrides))


def test_unknown_recipe_key() -> None:
    with pytest.raises(VomError, match="Key 'learning_rate' not in 'TrainConfig'"):
        load_config(TrainConfig(), RECIPES / "nom.yaml", ["learning_rate=3"])



def test_plot_command(tiny, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from vom_torchrl.cli import main

    result = train(tiny(total_frames=200))
    out = tmp_path / "curves.png"
    assert main(["plot", str(result.run_dir), "--out", str(out)]) == 0
    assert out.read_bytes()[:4] == b"\x89PNG"
    assert "of the centroid listener -> decoding listener gap" in capsys.readouterr().out
    assert main(["plot", str(tmp_path / "nothing")]) == 2


def test_random_variant_trains_nothing_and_draws_flat(tiny) -> None:
    import json

    from vom_torchrl.training.loop import RESULT

    result = train(tiny(variant="random"))
    assert result.updates == 0 and not (result.run_dir / CHECKPOINT).exists()
    frames, values = metric_series(result.run_dir / "metrics.csv", "eval/return_mean")
    assert frames == [0, 400] and values[0] == values[1] == pytest.approx(result.final_eval["eval/return_mean"],
                                                                          abs=1e-4)
    assert json.loads((result.run_dir / RESULT).read_text())["updates"] == 0
    assert train(tiny(variant="random")).final_eval == result.final_eval  # same seed, same numbers


def test_restore_plays_the_trained_learner(tiny) -> None:
    from vom_torchrl.train.run import restore
    from vom_torchrl.training.evaluate import evaluate
    from vom_torchrl.training.loop import EVAL_SEED_OFFSET, read_result

    config = tiny(variant="oracle_id")
    result = train(config)
    restored, setup = restore(result.run_dir)
    assert restored == config
    again = evaluate(setup.eval_env, setup.policy, 25, config.seed + EVAL_SEED_OFFSET)
    assert again == pytest.approx(result.final_eval)
    assert read_result(result.run_dir)["final_eval"] == pytest.approx(result.final_eval)
    assert read_result(result.run_dir)["kernels"]["cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    with pytest.raises(VomError, match="no checkpoint.pt in"):
        restore(result.run_dir.parent)


def test_a_nan_stop_is_recovered_by_resuming_at_a_lower_learning_rate(tiny) -> None:
    """The resumed learning rates reach the restored optimisers: a rate that blows the critics up
    stops the run at its last good checkpoint, and the old rate from there finishes it."""
    train(tiny(total_frames=200))
    with pytest.raises(VomError, match="non-finite loss_"):
        train(tiny(total_frames=600, lr_critic=1e38, lr_actor=1e38, grad_clip=1e38), resume=True)
    result = train(tiny(total_frames=600), resume=True)
    assert result.frames == 600 and math.isfinite(result.final_eval["eval/return_mean"])


def test_a_key_added_since_a_checkpoint_counts_at_its_default() -> None:
    """A checkpoint written before ``switch_prob`` existed resumes under its default, and only then."""
    from vom_torchrl.training.checkpoint import TRAIN_DEFAULTS, identity_changes

    now = {"lr_actor": 1e-4, "switch_prob": 0.0}
    assert identity_changes({"lr_actor": 1e-4}, now, TRAIN_DEFAULTS) == {}
    assert identity_changes({"lr_actor": 1e-4}, {**now, "switch_prob": 0.1}, TRAIN_DEFAULTS) == {
        "switch_prob": (0.0, 0.1)}
    assert identity_changes({"lr_actor": 1e-4}, now) == {"switch_prob": (None, 0.0)}  # no defaults given


def test_a_damaged_result_json_is_refused_naming_it(tmp_path: Path) -> None:
    from vom_torchrl.training.loop import RESULT, read_result

    (tmp_path / RESULT).write_text('{"frames": 4')
    with pytest.raises(VomError, match=f"corrupt run result manifest {tmp_path / RESULT}"):
        read_result(tmp_path)
