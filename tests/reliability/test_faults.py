"""Faults injected into real ``vom`` processes: a killed pipeline leaves no worker behind, and
running the same command again finishes it with the numbers of an uninterrupted run and no
duplicated metric rows; a second writer on a run folder is refused while the first runs."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

#: integration checks: real `vom` processes, killed and resumed; `pytest -m "not slow"` leaves them out
pytestmark = pytest.mark.slow

#: two arms of one seed: two workers to kill, and a run long enough to be killed in mid-training
RECIPE = textwrap.dedent("""
    seeds: [0]
    jobs: 2
    progress: false
    dataset_episodes: 4
    arms: [nom, oracle_id]
    identification_episodes: 10
    iicr_episodes: 6
    opponent_model: {steps: 2, width: 16, z_dim: 4, log_every: 1}
    train:
      num_envs: 2
      total_frames: 2000
      frames_per_batch: 50
      warmup_frames: 100
      updates_per_batch: 4
      batch_size: 32
      replay_capacity: 2000
      depth: 2
      width: 32
      eval_every: 500
      eval_episodes: 6
      checkpoint_every: 500
""")


def _children(pid: int) -> list[int]:
    """Children of every thread of ``pid`` (the pool may start its workers from another thread)."""
    return [int(c) for task in Path(f"/proc/{pid}/task").glob("*") for c in (task / "children").read_text().split()]


def _pool_processes(pid: int) -> list[int]:
    """The fork server that ``pid`` started and the pool's workers, its children."""
    servers = [c for c in _children(pid) if "multiprocessing.forkserver" in Path(f"/proc/{c}/cmdline").read_text()]
    return servers + [w for server in servers for w in _children(server)]


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"


def _command(tmp_path: Path) -> list[str]:
    recipe = tmp_path / "tiny.yaml"
    recipe.write_text(RECIPE)
    return [sys.executable, "-m", "vom_torchrl.cli", "run", "speaker_listener", "--config", str(recipe),
            f"out={tmp_path / 'run'}"]


def _numbers(out: Path) -> dict:
    """What the report says, without the wall clock."""
    results = json.loads((out / "results.json").read_text())
    return {k: v for k, v in results.items() if k != "wall_clock_s"}


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory: pytest.TempPathFactory) -> dict:
    folder = tmp_path_factory.mktemp("uninterrupted")
    done = subprocess.run(_command(folder), capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return _numbers(folder / "run")


def _start_and_kill(tmp_path: Path, sig: int) -> tuple[int, list[int], str]:
    """Start the pipeline, wait until both workers have logged training rows in this attempt (a
    resumed attempt first rewrites the rows of the last), send ``sig``."""
    started_at = time.time()
    proc = subprocess.Popen(_command(tmp_path), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    arms = [tmp_path / "run" / "arms" / name / "metrics.csv" for name in ("nom-s0", "oracle_id-s0")]

    def logged_in_this_attempt(metrics: Path) -> bool:
        return metrics.exists() and metrics.stat().st_mtime > started_at and len(metrics.read_text().splitlines()) > 20

    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None and not all(logged_in_this_attempt(a) for a in arms):
        time.sleep(0.1)
    assert proc.poll() is None, f"the pipeline ended before it could be killed: {proc.stderr.read()}"
    workers = _pool_processes(proc.pid)
    assert len(workers) >= 3, _children(proc.pid)
    os.kill(proc.pid, sig)
    proc.wait(timeout=60)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.2)
    return proc.returncode, workers, proc.stderr.read()


def _rows_unique(path: Path) -> bool:
    with path.open(newline="") as f:
        keys = [(r["frames"], r["metric"]) for r in csv.DictReader(f)]
    return len(keys) == len(set(keys))


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc; the parent-death watch is Linux's")
def test_a_killed_pipeline_leaves_no_worker_and_resumes(tmp_path: Path, uninterrupted: dict) -> None:
    """SIGTERM, then SIGKILL of the resumed attempt: each time no worker outlives the pipeline
    (SIGTERM ends it with one line and code 130; SIGKILL leaves the workers to the parent-death
    watch), and a third attempt ends with the numbers of an uninterrupted run."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        code, workers, err = _start_and_kill(tmp_path, sig)
        assert not [w for w in workers if _alive(w)], f"the fork server or workers outlived the pipeline ({sig.name})"
        if sig == signal.SIGTERM:
            assert code == 130 and err.strip().count("\n") == 0 and "interrupted" in err and "Traceback" not in err
    again = subprocess.run(_command(tmp_path), capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    for metrics in (tmp_path / "run" / "arms").glob("*/metrics.csv"):
        assert _rows_unique(metrics), metrics
    assert (tmp_path / "run" / "report.md").is_file()
    assert _numbers(tmp_path / "run") == uninterrupted


def test_a_second_writer_is_refused_while_the_first_trains(tmp_path: Path) -> None:
    run_dir = tmp_path / "train"
    command = [sys.executable, "-m", "vom_torchrl.cli", "train", "num_envs=2", "frames_per_batch=50",
               "total_frames=20000", "warmup_frames=100", "updates_per_batch=4", "batch_size=32", "depth=2",
               "width=32", "eval_every=1000", "eval_episodes=5", "checkpoint_every=1000", "progress=false",
               f"run_dir={run_dir}"]
    first = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not (run_dir / "metrics.csv").exists():
            time.sleep(0.2)
        second = subprocess.run(command, capture_output=True, text=True, timeout=120)
        assert second.returncode == 2
        assert f"is in use by another process (pid {first.pid})" in second.stderr
        assert second.stderr.count("\n") == 1
    finally:
        first.kill()
        first.wait()
