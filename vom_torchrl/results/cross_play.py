"""Cross-play matrices (``vom cross-play``) as committed results: the folder's small files copied
(:func:`collect_cross_play`) and the matrix rendered from them (:func:`cross_play_markdown`), which
``vom results table`` prints and docs/pools.md's generated block holds."""

from __future__ import annotations

from pathlib import Path

from vom_torchrl.errors import VomError
from vom_torchrl.io import atomic_write_text, read_manifest
from vom_torchrl.results.collect import CURVE
from vom_torchrl.training.logger import eval_curve_text

MATRIX = "cross_play.json"
FOLDER_FILES = ("cross_play.json", "cross_play.md", "cross_play.yaml", "provenance.json")
RUN_FILES = ("config.yaml", "result.json")


def is_cross_play(folder: Path) -> bool:
    return (folder / MATRIX).is_file()


def collect_cross_play(run_folder: Path, dest: Path) -> list[Path]:
    """``dest`` from a finished cross-play folder: the matrix, its config and provenance, each
    agent's row, and per best response its config, result and evaluation curve."""
    missing = [name for name in FOLDER_FILES if not (run_folder / name).is_file()]
    if missing:
        raise VomError(f"{run_folder} lacks {', '.join(missing)}: is it a finished vom cross-play folder?")
    written = [atomic_write_text(dest / n, (run_folder / n).read_text()) for n in FOLDER_FILES]
    rows = sorted((run_folder / "rows").glob("*.json"))
    written += [atomic_write_text(dest / "rows" / p.name, p.read_text()) for p in rows]
    for run in sorted(p for p in (run_folder / "best_responses").iterdir() if p.is_dir()):
        written += [atomic_write_text(dest / "best_responses" / run.name / n, (run / n).read_text()) for n in RUN_FILES]
        curve = dest / "best_responses" / run.name / CURVE
        written.append(atomic_write_text(curve, eval_curve_text(run / "metrics.csv")))
    return written


def cross_play_markdown(matrix: dict, heading: str = "#") -> str:
    """The matrix (mean ± 2 s.e. over seeds, the diagonal bold), the whole-pool NOM and random rows,
    and the modelling gap, under a heading of level ``heading``."""
    members = matrix["members"]
    pm = lambda m, e: f"{m:.2f} ± {e:.2f}"  # noqa: E731
    lines = [f"{heading} Cross-play: {matrix['task']}, pool `{matrix['pool']}`", "",
             f"Rows: NOM trained against one member alone; columns: the member it plays ({matrix['episodes']} greedy "
             f"episodes per cell); mean ± 2 s.e. over seeds {matrix['seeds']}.", "",
             "| best response to | " + " | ".join(f"member {m}" for m in members) + " |",
             "|---|" + "---:|" * len(members)]
    for i, m in enumerate(members):
        cells = [("**" + pm(matrix["mean"][i][j], matrix["two_se"][i][j]) + "**") if i == j
                 else pm(matrix["mean"][i][j], matrix["two_se"][i][j]) for j in range(len(members))]
        lines.append(f"| member {m} | " + " | ".join(cells) + " |")
    lines.append("| whole pool (NOM) | " + " | ".join(f"{v:.2f}" for v in matrix["whole_pool"]["per_member"]) + " |")
    lines.append("| random | " + " | ".join(f"{v:.2f}" for v in matrix["random"]["per_member"]) + " |")
    gap, err = matrix["modelling_gap"]
    share = matrix["gap_share_of_random_to_whole_pool"]
    lines += ["", f"Diagonal {pm(*matrix['diagonal'])}, off-diagonal {pm(*matrix['off_diagonal'])}: "
              f"**modelling gap {pm(gap, err)}**. Whole-pool NOM {pm(*matrix['whole_pool']['return'])}, random "
              f"{matrix['random']['return']:.2f}" + ("" if share is None else
                                                      f"; the gap is {share:.0%} of random → whole-pool NOM") + ".", ""]
    return "\n".join(lines)


def render_cross_play(folder: Path) -> str:
    """Every committed matrix under ``folder`` (itself, or its subfolders in name order), each
    with the command and commit that made it."""
    found = [folder] if is_cross_play(folder) else sorted(p for p in folder.iterdir() if is_cross_play(p))
    parts = []
    for path in found:
        matrix = read_manifest(path / MATRIX, "cross-play matrix")
        calls = read_manifest(path / "provenance.json", "provenance record").get("calls", [])
        made = "; ".join(dict.fromkeys(f"`{c.get('command', '?')}` at {str(c.get('commit', '?'))[:7]}"
                                       for c in calls))  # a resumed call once
        parts.append(cross_play_markdown(matrix, "###") + f"\nMade by {made} ({path}).\n")
    return "\n".join(parts)


#: where the shipped pools' committed cross-play matrices live (docs/pools.md's generated block)
POOL_MATRICES = "results/pools"


def cross_play_section() -> str:
    """docs/pools.md's closing section: a generated block of every committed matrix, which
    ``vom results update-docs docs/pools.md`` (and ``vom pool-report --out``) fills."""
    return ("\n## Cross-play: can a pool reward a model?\n\n"
            "For each member, NOM trained against that member alone (its best response), played against every member. "
            "A pool rewards an opponent model when a member's own best response does clearly better against it than "
            "the others' do: the *modelling gap* is the mean diagonal minus the mean off-diagonal cell. Matrices "
            f"committed under `{POOL_MATRICES}/`. How the `diverse` pools are chosen from such matrices, and what "
            "was tried and measured on each task: [diverse-pools.md](diverse-pools.md).\n\n"
            f"<!-- generated by: vom results table {POOL_MATRICES} -->\n<!-- end generated -->\n")
