"""What a sweep folder records of its trials: one ``trial.json`` in each trial's folder, written
by whatever ran the trial (this process, a Ray Tune worker, a SLURM array task, an Optuna journal
worker), and ``trials.csv``, the table of them all that the driver writes.

The trial records are the truth and the table is their summary: a driver killed before it wrote
the table loses nothing, and a rerun reads the finished trials back from their folders instead of
training them again. A row (and a record) holds the trial's number and id, its status (``ok``,
``failed``, or ``stopped`` by an early-stopping scheduler), the objective, its wall clock and job
seconds, and one column per dimension of the space.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

from vom_torchrl.errors import VomError
from vom_torchrl.io import atomic_write_text, read_manifest

FIXED_COLUMNS = ["trial", "id", "status", "objective", "wall_clock_s", "job_seconds"]
STATUSES = ("ok", "failed", "stopped")
#: a trial's own record, in its folder (``OUT/trials/ID/``)
RECORD = "trial.json"


def is_finished(row: dict[str, Any]) -> bool:
    """A trial no rerun trains again: it finished, or a scheduler stopped it as hopeless (a
    failed one is retried)."""
    return row["status"] in ("ok", "stopped")


def write_record(folder: Path, row: dict[str, Any]) -> None:
    atomic_write_text(folder / RECORD, json.dumps({k: row[k] for k in sorted(row)}, indent=2) + "\n")


def record_if_missing(folder: Path, row: dict[str, Any]) -> None:
    """``row`` as the trial's record unless the trial wrote its own: what an engine records of a
    trial it saw end without one (stopped by a scheduler, its worker lost)."""
    if not (folder / RECORD).is_file():
        write_record(folder, row)


def read_records(out: Path, dimensions: list[str]) -> dict[str, dict]:
    """Every trial record under ``OUT/trials``, by id; a damaged one is refused in one line."""
    rows = {}
    for path in sorted((out / "trials").glob(f"*/{RECORD}")):
        row = read_manifest(path, "trial record")
        _check_row(row, dimensions, f"trial record {path}")
        rows[str(row["id"])] = row
    return rows


def read_rows(path: Path, dimensions: list[str]) -> dict[str, dict]:
    """The rows of ``trials.csv``, by id (empty if there is none yet)."""
    if not path.is_file():
        return {}
    try:
        rows = list(csv.DictReader(path.open(newline="")))
    except (OSError, csv.Error, UnicodeDecodeError) as err:
        raise VomError(f"cannot read {path}: {err}") from None
    missing = [c for c in (*FIXED_COLUMNS, *dimensions) if rows and c not in rows[0]]
    if missing:
        raise VomError(f"{path} lacks the columns {', '.join(missing)}: it was not written by this sweep")
    for line, row in enumerate(rows, start=2):
        _check_row(row, dimensions, f"{path} line {line}")
    return {r["id"]: r for r in rows}


def _check_row(row: dict[str, Any], dimensions: list[str], where: str) -> None:
    damaged = (not str(row.get("trial", "")).isdigit() or not row.get("id") or None in row.values()
               or any(c not in row for c in (*FIXED_COLUMNS, *dimensions)))
    if damaged or row["status"] not in STATUSES or (row["status"] == "ok" and not _is_number(row["objective"])):
        raise VomError(f"{where} is damaged (trial {row.get('trial')!r}, id {row.get('id')!r}): "
                       "delete it and run the sweep again")


def _is_number(text: Any) -> bool:
    try:
        float(text)
    except (TypeError, ValueError):
        return False
    return True


def write_rows(path: Path, rows: dict[str, dict], dimensions: list[str]) -> None:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, [*FIXED_COLUMNS, *dimensions, "error"], extrasaction="ignore")
    writer.writeheader()
    for row in sorted(rows.values(), key=lambda r: int(r["trial"])):
        writer.writerow(row)
    atomic_write_text(path, buffer.getvalue())
