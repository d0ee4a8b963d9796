"""Run (or resume) a sweep: the sweep file checked trial by trial, then its pending trials on the
engine the pipeline's executor names (:mod:`vom_torchrl.sweep.engines`).

The sweep folder is the record::

    OUT/sweep.yaml       the sweep as resolved (what this folder was asked to do)
    OUT/trials.csv       trial, id, status, objective, wall clock, job seconds, one column per dimension
    OUT/sweep.png        the summary figure
    OUT/stages.json      which trial folder makes each set of dataset and embedding-network settings
    OUT/trials/ID/       each trial's pipeline run folder (ID: a digest of its assignment), with
                         its record, trial.json, once it has ended

Run again, the sweep skips the trials whose records say they finished; a trial cut off mid-run
has the same assignment (a grid's point; for Optuna, the study's history asks the same trials)
and so the same folder, where its pipeline resumes from its checkpoints. A failed trial is
recorded with its error; a grid retries it on the next run.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, cast

import yaml
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from vom_torchrl.errors import VomError, first_line
from vom_torchrl.extras import require
from vom_torchrl.io import atomic_write_text, folder_lock
from vom_torchrl.pipeline.config import pipeline_config
from vom_torchrl.sweep.config import SweepConfig
from vom_torchrl.sweep.engines import sweep_engine
from vom_torchrl.sweep.plot import plot_sweep
from vom_torchrl.sweep.records import read_records, read_rows
from vom_torchrl.sweep.space import Space
from vom_torchrl.sweep.trial import objective_arm, prepare_trial


def run_sweep(config: SweepConfig) -> Path:
    """Every trial the sweep still lacks; returns the path of ``trials.csv``."""
    space = Space(config.space)
    out = Path(config.out)
    base = pipeline_config(config.recipe, list(config.overrides))
    if "arms" not in space.names:  # else each trial's own arms are checked as it is prepared
        objective_arm(config, base.arms)
    if config.method == "optuna":
        require("optuna", "sweep", "method optuna")
        space.optuna_distributions()  # a bad range stops here
    else:
        next(space.grid())  # a range in a grid stops here
    for number, assignment in enumerate(space.probes()):  # a bad value is refused before anything is written
        prepare_trial(config, space, number, assignment)
    engine = sweep_engine(config, space, base)
    with folder_lock(out, "sweep folder"):
        _refuse_changed_sweep(out, config)
        atomic_write_text(out / "sweep.yaml", OmegaConf.to_yaml(OmegaConf.structured(config)))
        rows = {**read_rows(out / "trials.csv", space.names), **read_records(out, space.names)}
        if rows:  # a driver killed before it wrote the table: its trials' records hold it
            engine.write(rows)
        engine.run(rows)
        rows = {**rows, **read_records(out, space.names)}  # trials other drivers or workers finished
        engine.write(rows)
        plot_sweep(sorted(rows.values(), key=lambda r: int(r["trial"])), space.names, out / "sweep.png",
                   config.direction == "maximize",
                   f"{config.method} sweep, objective: {config.objective_arm or 'the first arm of each trial'}")
    return out / "trials.csv"


def _refuse_changed_sweep(out: Path, config: SweepConfig) -> None:
    """A folder holds one sweep: what makes its trials (recipe, overrides, objective, method) may
    not change; the budget (trials, parallel_trials) and the engine's keys may."""
    path = out / "sweep.yaml"
    if not path.is_file():
        return
    try:
        then = OmegaConf.to_container(OmegaConf.load(path))
    except (OmegaConfBaseException, yaml.YAMLError, ValueError, UnicodeDecodeError) as err:
        raise VomError(f"damaged sweep file {path}: {first_line(err)}; delete it (the trials' folders are "
                       "kept)") from None
    if not isinstance(then, dict):
        raise VomError(f"damaged sweep file {path}: it holds a {type(then).__name__}, not the sweep's keys; delete it")
    now = cast(dict[str, Any], OmegaConf.to_container(OmegaConf.structured(config)))  # a dataclass's: a dict
    changed = [k for k in ("recipe", "overrides", "method", "objective_arm", "direction", "space", "sampler_seed",
                           "share_stages") if then.get(k) != now.get(k)]
    if changed:
        raise VomError(f"{out} holds a sweep with other {', '.join(changed)}: give the sweep another out= or "
                       "delete that folder")
