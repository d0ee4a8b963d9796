"""A committed results folder (``results/RECIPE/TASK/``, written by :mod:`.collect`) read back,
every file checked: a missing or malformed one is refused in one line that names it."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import yaml
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from vom_torchrl.errors import VomError, first_line
from vom_torchrl.evaluation.eval_pool_table import ROW_KEYS
from vom_torchrl.io import read_manifest, require_keys
from vom_torchrl.results.collect import CURVE, FOLDER_FILES
from vom_torchrl.training.checkpoint import REPORTING_KEYS
from vom_torchrl.training.logger import read_metrics

#: the config keys in which two seeds of one arm differ and are still one experiment: where they
#: live and report, the seed, and the opponent model's file (one per seed)
PER_SEED_KEYS = (*REPORTING_KEYS, "seed", "opponent_model")


@dataclass(frozen=True)
class ArmRun:
    """One arm x seed: its final greedy return and the code that made it."""

    arm: str
    seed: int
    variant: str
    final_return: float
    commit: str  # the git commit, "+dirty" when tracked files differed from it, "unknown" outside git
    #: the config but :data:`PER_SEED_KEYS`, with only the arm's own variant settings: what two seeds
    #: of one arm must share to be tabled as one experiment
    settings: dict[str, Any]
    opponent_model: str | None  # the model file's stem ("vae-s0"), for arms that read one
    wall_clock_s: float | None = None  # the run's training wall clock, where its result.json records one
    kernels: str | None = None  # the CPU kernels it trained on ("AVX512"), where its result.json records them


@dataclass(frozen=True)
class TaskResults:
    folder: Path
    task: str
    pool: str
    arms: list[str]  # in the pipeline's order
    runs: list[ArmRun]
    summary: dict[str, Any]  # results.json: the IICR and identification tables
    command: str  # the last vom run call that wrote the folder

    def returns(self, arm: str) -> list[float]:
        return [r.final_return for r in sorted(self.runs, key=lambda r: r.seed) if r.arm == arm]

    @property
    def commits(self) -> dict[str, list[str]]:
        """commit -> the runs it made."""
        found: dict[str, list[str]] = {}
        for run in self.runs:
            found.setdefault(run.commit, []).append(f"{run.arm}-s{run.seed}")
        return found

    def identification(self, arm: str, key: str | None = None) -> dict[str, float] | None:
        """``arm``'s identification (table 5.4's agreement), or its ``key`` part ("true_id"), where
        results.json gives it a mean and s.e."""
        row = self.summary["identification"].get(arm)
        row = row.get(key) if key and isinstance(row, dict) else row
        return row if isinstance(row, dict) and "mean" in row and "se" in row else None

    def iicr_against_agents(self) -> dict[str, float] | None:
        """The VAE's IICR on one last-step sample against the trained agents (table 5.3's protocol)."""
        iicr = self.summary["iicr"]
        vae = iicr.get("vae") if isinstance(iicr, dict) else None
        sample = vae.get("against_agent_sample") if isinstance(vae, dict) else None
        return sample if isinstance(sample, dict) and "mean" in sample and "two_se" in sample else None

    @property
    def kernels(self) -> list[str]:
        """The CPU kernels the runs recorded: one seed repeats its numbers only on the same ones."""
        return sorted({run.kernels for run in self.runs if run.kernels is not None})


def _yaml(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise VomError(f"results file not found: {path}")
    try:
        loaded = OmegaConf.to_container(OmegaConf.load(path))
    except (OmegaConfBaseException, yaml.YAMLError, ValueError, UnicodeDecodeError) as err:
        raise VomError(f"malformed results file {path}: {first_line(err)}") from None
    if not isinstance(loaded, dict):
        raise VomError(f"malformed results file {path}: it holds a {type(loaded).__name__}, not a mapping")
    return cast(dict[str, Any], loaded)  # a YAML file's mapping: its keys are text


def _number(value: Any, path: Path, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise VomError(f"malformed results file {path}: {key} is {value!r}, not a finite number")
    return float(value)


def _commit(code: Any, path: Path) -> str:
    if not isinstance(code, dict) or "commit" not in code:
        raise VomError(f"malformed results file {path}: code is {code!r}, not a commit record")
    commit = code["commit"] or "unknown"
    return f"{commit}+dirty" if code.get("dirty") else str(commit)


def _kernels(result: dict[str, Any], path: Path) -> str | None:
    kernels = result.get("kernels")
    if kernels is None:  # runs made before the kernels were recorded
        return None
    if not isinstance(kernels, dict) or not isinstance(kernels.get("cpu_capability"), str):
        raise VomError(f"malformed results file {path}: kernels is {kernels!r}, not a cpu_capability record")
    return str(kernels["cpu_capability"])


def _settings(config: dict[str, Any]) -> dict[str, Any]:
    settings = {k: v for k, v in config.items() if k not in PER_SEED_KEYS}
    by_variant = settings.pop("variant_settings", None)
    if isinstance(by_variant, dict) and config["variant"] in by_variant:
        settings["variant_settings"] = by_variant[config["variant"]]
    return settings


def read_arm_run(folder: Path) -> ArmRun:
    result_path, config_path = folder / "result.json", folder / "config.yaml"
    result = read_manifest(result_path, "run result")
    require_keys(result, ("final_eval", "code"), "run result", result_path)
    if not isinstance(result["final_eval"], dict):
        raise VomError(f"malformed results file {result_path}: final_eval is not a mapping")
    final = _number(result["final_eval"].get("eval/return_mean"), result_path, "final_eval.eval/return_mean")
    config = _yaml(config_path)
    for key in ("variant", "seed"):
        if key not in config:
            raise VomError(f"malformed results file {config_path}: it lacks {key}")
    arm, sep, seed = folder.name.rpartition("-s")
    if not sep or not seed.isdigit() or int(seed) != config["seed"]:
        raise VomError(f"results folder {folder} is not named ARM-sSEED after its config's seed {config['seed']}")
    if not (folder / CURVE).is_file():
        raise VomError(f"results file not found: {folder / CURVE}")
    read_metrics(folder / CURVE)  # refuses a damaged curve in one line
    model = config.get("opponent_model")
    clock = result.get("wall_clock_s")
    return ArmRun(arm, int(seed), str(config["variant"]), final, _commit(result["code"], result_path),
                  _settings(config), Path(str(model)).stem if model else None,
                  _number(clock, result_path, "wall_clock_s") if clock is not None else None,
                  _kernels(result, result_path))


def _check_eval_pools(pools: Any, path: Path) -> None:
    """``results.json``'s ``eval_pools`` (pool -> arm -> row), where the run played any: every row
    with every key its table reads."""
    if not isinstance(pools, dict) or not all(isinstance(rows, dict) for rows in pools.values()):
        raise VomError(f"malformed results file {path}: eval_pools is not a mapping of pools to arms")
    for name, rows in pools.items():
        for arm, row in rows.items():
            lacking = [k for k in ROW_KEYS if not isinstance(row, dict) or k not in row]
            if lacking:
                raise VomError(f"malformed results file {path}: eval_pools.{name}.{arm} lacks {', '.join(lacking)}")
            for key in ("mean", "two_se"):
                _number(row[key], path, f"eval_pools.{name}.{arm}.{key}")


def read_pipeline(folder: Path) -> dict[str, Any]:
    """The ``pipeline.yaml`` of one task's results folder: what its ``vom run`` was asked to do."""
    return _yaml(folder / "pipeline.yaml")


def read_task_results(folder: Path) -> TaskResults:
    """Every file of one task's results folder, checked."""
    for name in FOLDER_FILES:
        if not (folder / name).is_file():
            raise VomError(f"results file not found: {folder / name}")
    summary = read_manifest(folder / "results.json", "results table")
    require_keys(summary, ("task", "pool", "returns", "iicr", "identification"), "results table",
                 folder / "results.json")
    _check_eval_pools(summary.get("eval_pools", {}), folder / "results.json")
    pipeline = read_pipeline(folder)
    arms = pipeline.get("arms")
    if not isinstance(arms, list) or not arms:
        raise VomError(f"malformed results file {folder / 'pipeline.yaml'}: arms is {arms!r}")
    provenance = read_manifest(folder / "provenance.json", "provenance record")
    require_keys(provenance, ("calls",), "provenance record", folder / "provenance.json")
    calls = provenance["calls"]
    if not isinstance(calls, list) or not calls or not isinstance(calls[-1], dict) or "command" not in calls[-1]:
        raise VomError(f"malformed results file {folder / 'provenance.json'}: calls holds no command")
    arm_dirs = sorted(p for p in (folder / "arms").iterdir() if p.is_dir()) if (folder / "arms").is_dir() else []
    runs = [read_arm_run(p) for p in arm_dirs]
    for arm in arms:
        if not any(r.arm == arm for r in runs):
            raise VomError(f"results folder {folder} has no run of arm {arm!r}, which its pipeline.yaml names")
    return TaskResults(folder, str(summary["task"]), str(summary["pool"]), [str(a) for a in arms], runs, summary,
                       str(calls[-1]["command"]))
