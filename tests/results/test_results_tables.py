"""``vom results``: a run folder collected into committed files, its tables generated from them, and
every damaged input refused in one line, on hand-made folders whose numbers are known."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from vom_torchrl.cli import main
from vom_torchrl.errors import VomError
from vom_torchrl.results.collect import collect_results
from vom_torchrl.results.doc_blocks import blocks, update_blocks
from vom_torchrl.evaluation.curves import mean_and_2se
from vom_torchrl.results.read import read_task_results
from vom_torchrl.results.tables import merged, render

COMMIT = "a" * 40
#: final greedy returns per arm and seed: NOM −10 ± 1.15, oracle-id −4 ± 1.15 (2 s.e.), so the gap
#: is 6 ± 1.63 and TOM, at −7, closes half of it
FINALS = {"nom": [-9.0, -10.0, -11.0], "oracle_id": [-3.0, -4.0, -5.0], "tom": [-6.0, -7.0, -8.0]}


def make_run_folder(folder: Path, finals: dict[str, list[float]], commits: dict[str, str] | None = None,
                    first_seed: int = 0, settings: str = "", summary: dict | None = None) -> Path:
    """What a finished ``vom run`` leaves that ``collect`` reads, written by hand: ``finals`` from seed
    ``first_seed`` on, ``settings`` (YAML lines) in every arm's config, TOM reading the VAE of its
    seed, and ``summary`` in place of the results table's IICR and identification."""
    folder.mkdir(parents=True)
    (folder / "pipeline.yaml").write_text("task: spread\narms:\n" + "".join(f"- {a}\n" for a in finals))
    (folder / "report.md").write_text("# spread\n")
    (folder / "provenance.json").write_text(json.dumps({"calls": [{"command": "vom run spread", "commit": COMMIT}]}))
    (folder / "results.json").write_text(json.dumps({
        "task": "spread", "pool": "thesis", "returns": {}, **(summary or {
            "iicr": {}, "identification": {"tom": {"mean": 0.5, "se": 0.01, "true_id": {"mean": 0.4, "se": 0.02}}}})}))
    for arm, values in finals.items():
        for seed, value in enumerate(values, start=first_seed):
            run = folder / "arms" / f"{arm}-s{seed}"
            run.mkdir(parents=True)
            model = f"opponent_model: {folder}/models/vae-s{seed}.safetensors\n" if arm == "tom" else ""
            (run / "config.yaml").write_text(f"variant: {arm}\nseed: {seed}\nrun_dir: {run}\n{model}{settings}")
            commit = (commits or {}).get(f"{arm}-s{seed}", COMMIT)
            (run / "result.json").write_text(json.dumps({"final_eval": {"eval/return_mean": value},
                                                         "code": {"commit": commit, "dirty": False}}))
            (run / "metrics.csv").write_text(f"frames,metric,value\n0,train/loss,1.0\n100,eval/return_mean,{value}\n")
            (run / "checkpoint.pt").write_bytes(b"not collected")
    return folder


@pytest.fixture
def collected(tmp_path: Path) -> Path:
    dest = tmp_path / "results" / "thesis" / "spread"
    collect_results(make_run_folder(tmp_path / "run", FINALS), dest)
    return dest


def test_collect_keeps_the_small_files_and_the_evaluation_curve_only(collected: Path) -> None:
    run = collected / "arms" / "nom-s0"
    assert sorted(p.name for p in run.iterdir()) == ["config.yaml", "curve.csv", "result.json"]
    assert run.joinpath("curve.csv").read_text() == "frames,metric,value\n100,eval/return_mean,-9.0\n"
    assert (collected / "provenance.json").is_file() and not (collected / "checkpoint.pt").exists()


def test_a_ceiling_of_another_arm_measures_the_shares_to_it(collected: Path) -> None:
    """The quick default has no oracle-id arm: its shares are of NOM → TOM (``--ceiling tom``)."""
    text = render(collected.parent, ceiling="tom")
    assert "Gap (TOM − NOM): +3.00 ± 1.63 (2 s.e.)." in text
    assert "| share of NOM → TOM |" in text and "| tom | tom | -7.00 ± 1.15 | -6.00 / -7.00 / -8.00 | 100% |" in text
    assert "| oracle_id | oracle_id | -4.00 ± 1.15 | -3.00 / -4.00 / -5.00 | 200% |" in text
    with pytest.raises(VomError, match="--summary reads the thesis's ceiling, oracle_id; leave --ceiling out"):
        render(collected.parent, summary=True, ceiling="tom")


def test_the_table_gives_the_available_gap_and_each_arms_share_of_it(collected: Path) -> None:
    text = render(collected.parent)
    assert "Available gap (oracle-id − NOM): +6.00 ± 1.63 (2 s.e.)." in text
    assert "| tom | tom | -7.00 ± 1.15 | -6.00 / -7.00 / -8.00 | 50% | 50.0 ± 1.0% | 40.0 ± 2.0% |" in text
    assert "| oracle_id | oracle_id | -4.00 ± 1.15 |" in text and "commit aaaaaaa" in text
    summary = render(collected.parent, summary=True)
    assert "| spread | -10.00 ± 1.15 | -4.00 ± 1.15 | +6.00 ± 1.63 | -7.00 ± 1.15 (50%) |  |" in summary


@pytest.mark.parametrize(("finals", "said", "tom_row"), [
    ({"nom": [-9.0, -10.0, -11.0], "oracle_id": [-8.0, -9.5, -11.0], "tom": [-6.0, -7.0, -8.0]},
     "oracle-id is within two standard errors of NOM", "| tom | tom | -7.00 ± 1.15 | -6.00 / -7.00 / -8.00 |  |"),
    # oracle-id 3 below NOM (2 s.e. 1.63): TOM, level with it, would otherwise read 100% for doing worse than NOM
    ({"nom": [-9.0, -10.0, -11.0], "oracle_id": [-12.0, -13.0, -14.0], "tom": [-12.0, -13.0, -14.0]},
     "Available gap (oracle-id − NOM): -3.00 ± 1.63 (2 s.e.): oracle-id is below NOM by more than",
     "| tom | tom | -13.00 ± 1.15 | -12.00 / -13.00 / -14.00 |  |"),
])
def test_a_gap_that_is_not_open_is_said_and_gets_no_shares(tmp_path: Path, finals, said, tom_row) -> None:
    """A ceiling within two standard errors of NOM, or below it by more, leaves no gap to close."""
    dest = tmp_path / "r" / "spread"
    collect_results(make_run_folder(tmp_path / "run", finals), dest)
    text = render(dest)
    assert said in text
    assert tom_row in text


def test_runs_of_two_commits_are_refused_unless_accepted_and_then_said(tmp_path: Path, capsys) -> None:
    dest = tmp_path / "r" / "spread"
    collect_results(make_run_folder(tmp_path / "run", FINALS, {"tom-s2": "b" * 40}), dest)
    assert main(["results", "table", str(dest)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "2 commits" in err and "tom-s2" in err and "--allow-mixed-commits" in err
    assert main(["results", "table", str(dest), "--allow-mixed-commits"]) == 0
    assert "Accepted with --allow-mixed-commits" in capsys.readouterr().out


def test_the_cpu_kernels_the_runs_recorded_are_named_beside_the_commit(tmp_path: Path) -> None:
    """One seed repeats its numbers only on the same kernels: a table says which ones made it, and
    runs made before the kernels were recorded say nothing."""
    run = make_run_folder(tmp_path / "run", FINALS)
    assert ", commit aaaaaaa). " in render(_collected(run, tmp_path / "r0" / "spread").parent)
    for seed_run in (run / "arms").iterdir():
        result = json.loads((seed_run / "result.json").read_text())
        kernels = "AVX2" if seed_run.name == "tom-s2" else "AVX512"
        (seed_run / "result.json").write_text(json.dumps({**result, "kernels": {"cpu_capability": kernels}}))
    assert ", commit aaaaaaa, AVX2 and AVX512 kernels). " in render(_collected(run, tmp_path / "r1" / "spread").parent)


def _collected(run: Path, dest: Path) -> Path:
    collect_results(run, dest)
    return dest


def test_arms_of_another_folder_join_the_ceiling_of_one_labelled_by_commit(tmp_path: Path, capsys) -> None:
    """``--with``: NOM and oracle-id from one folder, TOM run later (another commit) in another."""
    ceiling = tmp_path / "results" / "thesis" / "spread"
    collect_results(make_run_folder(tmp_path / "run", {"nom": FINALS["nom"], "oracle_id": FINALS["oracle_id"]}),
                    ceiling)
    arms = tmp_path / "results" / "thesis_arms" / "spread"
    collect_results(make_run_folder(tmp_path / "later", {"tom": FINALS["tom"]},
                                    {f"tom-s{s}": "b" * 40 for s in range(3)}), arms)
    assert main(["results", "table", str(ceiling.parent), "--with", str(arms.parent)]) == 2  # two commits
    assert "2 commits" in capsys.readouterr().err
    text = render(ceiling.parent, allow_mixed_commits=True, more=[arms.parent])
    assert "| tom | tom | -7.00 ± 1.15 | -6.00 / -7.00 / -8.00 | 50% | 50.0 ± 1.0% | 40.0 ± 2.0% |" in text
    assert "commit aaaaaaa, bbbbbbb" in text and "Accepted with --allow-mixed-commits" in text
    summary = render(ceiling.parent, summary=True, allow_mixed_commits=True, more=[arms.parent])
    assert "| spread | -10.00 ± 1.15 | -4.00 ± 1.15 | +6.00 ± 1.63 | -7.00 ± 1.15 (50%) |  |" in summary
    with pytest.raises(VomError, match="both hold arm nom at seed"):
        render(ceiling.parent, allow_mixed_commits=True, more=[ceiling.parent])
    # a second --with adds its arms too, through the CLI as through render
    grover = tmp_path / "results" / "thesis_warm" / "spread"
    collect_results(make_run_folder(tmp_path / "warm", {"grover": FINALS["tom"]}), grover)
    assert main(["results", "table", str(ceiling.parent), "--with", str(arms.parent), "--with", str(grover.parent),
                 "--allow-mixed-commits"]) == 0
    assert "| grover | grover | -7.00 ± 1.15 |" in capsys.readouterr().out


def _measures(agreement: list[float], true_id: list[float], kl: float, iicr: list[float]) -> dict:
    """A results table's identification and IICR rows over hand-picked per-seed values."""
    def row(values: list[float], spread: str) -> dict:
        mean, two_se = mean_and_2se(values)
        return {"mean": mean, spread: two_se if spread == "two_se" else two_se / 2}

    return {"identification": {"tom": {"per_seed": agreement, **row(agreement, "se"), "kl_replay": kl, "kl_fresh": kl,
                                       "true_id": {"per_seed": true_id, **row(true_id, "se")}}},
            "iicr": {"vae": {"models": len(iicr), "held_out": {"per_model": iicr, **row(iicr, "two_se")},
                             "against_agent_sample": {"per_seed": iicr, **row(iicr, "two_se")}}}}


def test_more_seeds_of_the_same_arms_in_another_folder_pool_into_one_row(tmp_path: Path) -> None:
    """Seeds 3 and 4 run later beside seeds 0-2: one row per arm over five seeds, its identification
    and the VAEs' IICR pooled; arms left with fewer seeds are named with theirs; the same seed twice,
    or other settings, is refused."""
    first = tmp_path / "results" / "thesis_tuned" / "spread"
    collect_results(make_run_folder(tmp_path / "run", FINALS, summary=_measures(
        [0.4, 0.5, 0.6], [0.3, 0.4, 0.5], 1.0, [0.7, 0.8, 0.9])), first)
    more = tmp_path / "results" / "thesis_tuned_seeds" / "spread"
    collect_results(make_run_folder(tmp_path / "more", {arm: [sum(v) / 3] * 2 for arm, v in FINALS.items()},
                                    first_seed=3, summary=_measures([0.5, 0.5], [0.4, 0.4], 2.0, [0.8, 0.8])), more)
    text = render(first.parent, more=[more.parent])
    assert "learner seeds [0, 1, 2, 3, 4]" in text and "Available gap (oracle-id − NOM): +6.00 ± 0.89 (2 s.e.)." in text
    assert "| nom | nom | -10.00 ± 0.63 | -9.00 / -10.00 / -11.00 / -10.00 / -10.00 | 0% |" in text
    assert ("| tom | tom | -7.00 ± 0.63 | -6.00 / -7.00 / -8.00 / -7.00 / -7.00 | 50% | 50.0 ± 3.2% | 40.0 ± 3.2% |"
            in text)
    assert "last-step sample against the trained agents): 0.800 ± 0.063 (2 s.e.)." in text
    pooled = merged(read_task_results(first), read_task_results(more)).summary
    assert pooled["identification"]["tom"]["kl_replay"] == pytest.approx(1.4) and pooled["iicr"]["vae"]["models"] == 5
    with pytest.raises(VomError, match="both hold arm nom at seed"):
        render(first.parent, more=[first.parent])
    only_nom = tmp_path / "results" / "nom_seeds" / "spread"
    collect_results(make_run_folder(tmp_path / "nom", {"nom": [-10.0]}, first_seed=3), only_nom)
    assert "learner seeds [0, 1, 2, 3]; oracle_id [0, 1, 2]; tom [0, 1, 2], commit" in render(first.parent,
                                                                                               more=[only_nom.parent])
    other = tmp_path / "results" / "gamma" / "spread"
    collect_results(make_run_folder(tmp_path / "gamma", {"tom": [-7.0]}, first_seed=3, settings="gamma: 0.9\n"), other)
    with pytest.raises(VomError, match="arm tom in .* differs in gamma, not only in its seeds"):
        render(first.parent, more=[other.parent])


def _played(finals: dict[str, list[float]], ids: dict[str, list[float]]) -> dict:
    """``results.json``'s ``eval_pools`` row per arm: ``finals`` played against ``unseen``."""
    return {arm: {"mean": mean_and_2se(v)[0], "two_se": mean_and_2se(v)[1], "per_seed": v,
                  "own_pool": list(mean_and_2se(FINALS.get(arm, FINALS["tom"]))), "true_id_accuracy": ids.get(arm)}
            for arm, v in finals.items()}


def test_pools_played_after_training_are_tabled_below_the_arms_and_their_games_collected(tmp_path: Path) -> None:
    """``eval_pools``: the report's table, generated from the committed results.json; each game's
    file is collected; another folder's arms join a pool both played; an arm played twice is refused."""
    unseen = _played({"nom": [-12.0, -13.0, -14.0], "tom": [-9.0, -10.0, -11.0]}, {"tom": [0.5, 0.1]})
    summary = {"iicr": {}, "identification": {}, "eval_pools": {"unseen": unseen}}
    run = make_run_folder(tmp_path / "run", FINALS, summary=summary)
    (run / "eval_pools" / "unseen").mkdir(parents=True)
    (run / "eval_pools" / "unseen" / "nom-s0.json").write_text('{"return": [-12.0, 0.0]}')
    dest = tmp_path / "results" / "generalisation" / "spread"
    collect_results(run, dest)
    assert (dest / "eval_pools" / "unseen" / "nom-s0.json").read_text() == '{"return": [-12.0, 0.0]}'
    text = render(dest.parent)
    assert "**Against `unseen`** (after training; the run's eval_pools game files)" in text
    assert "| nom | -13.00 ± 1.15 | -10.00 ± 1.15 | 3 |  |" in text
    assert "| oracle_id | not played: it reads its own pool's member ids | | | |" in text
    assert "| tom | -10.00 ± 1.15 | -7.00 ± 1.15 | 3 | 50.0 ± 10.0% |" in text
    later = tmp_path / "results" / "generalisation_arms" / "spread"
    collect_results(make_run_folder(tmp_path / "later", {"grover": FINALS["tom"]}, summary={
        "iicr": {}, "identification": {}, "eval_pools": {"unseen": _played({"grover": [-8.0]}, {})}}), later)
    assert "| grover | -8.00 ± 0.00 |" in render(dest.parent, more=[later.parent])
    seeds = tmp_path / "results" / "generalisation_seeds" / "spread"
    collect_results(make_run_folder(tmp_path / "seeds", {"nom": [-10.0]}, first_seed=3, summary={
        "iicr": {}, "identification": {}, "eval_pools": {"unseen": _played({"nom": [-12.0]}, {})}}), seeds)
    with pytest.raises(VomError, match="both played nom against 'unseen' after training"):
        render(dest.parent, more=[seeds.parent])
    assert main(["results", "figure", str(dest), "--out", str(tmp_path / "unseen.png")]) == 0
    assert (tmp_path / "unseen.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    (run / "eval_pools" / "unseen" / "nom-s0.json").unlink()
    collect_results(run, dest)  # dest stays the run folder's image
    assert not (dest / "eval_pools" / "unseen" / "nom-s0.json").exists()


@pytest.mark.parametrize(("damage", "named"), [
    (lambda d: (d / "results.json").unlink(), "results.json"),
    (lambda d: (d / "arms" / "tom-s1" / "result.json").write_text("{not json"), "tom-s1/result.json"),
    (lambda d: (d / "arms" / "tom-s1" / "result.json").write_text('{"final_eval": {}, "code": {"commit": null}}'),
     "tom-s1/result.json"),
    (lambda d: (d / "arms" / "tom-s1" / "result.json").write_text(json.dumps({
        "final_eval": {"eval/return_mean": -7.0}, "code": {"commit": COMMIT}, "kernels": "AVX2"})),
     "tom-s1/result.json: kernels"),
    (lambda d: (d / "arms" / "nom-s0" / "config.yaml").write_text("variant: [unclosed"), "nom-s0/config.yaml"),
    (lambda d: (d / "arms" / "nom-s0" / "curve.csv").write_text("a,b\n1,2\n"), "nom-s0"),
    (lambda d: (d / "provenance.json").write_text("[]"), "provenance.json"),
    (lambda d: (d / "results.json").write_text(json.dumps({
        "task": "spread", "pool": "thesis", "returns": {}, "iicr": {}, "identification": {},
        "eval_pools": {"unseen": {"nom": {}}}})), "eval_pools.unseen.nom lacks mean"),
])
def test_a_missing_or_malformed_file_is_refused_in_one_line_naming_it(collected: Path, capsys, damage, named) -> None:
    damage(collected)
    assert main(["results", "table", str(collected.parent)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("vom: error: ") and named in err and "\n" not in err


def test_holdout_runs_table_each_member_left_out_beside_the_members_trained_on(tmp_path: Path, capsys) -> None:
    """``--holdout``: one folder per member K of ``vom run ... holdout=K``; each arm's return against
    K alone, their mean over the members, and its return against the pool it trained on."""
    folder = tmp_path / "results" / "generalisation" / "spread_holdout"
    for member in (0, 1):
        left_out = {"nom": [-12.0 - member] * 3, "tom": [-9.0 - member, -10.0 - member, -11.0 - member]}
        run = make_run_folder(tmp_path / f"run{member}", FINALS, summary={
            "iicr": {}, "identification": {}, "eval_pools": {f"thesis:{member}": _played(left_out, {}),
                                                             "unseen": _played({"nom": [0.0]}, {})}})
        (run / "pipeline.yaml").write_text((run / "pipeline.yaml").read_text() + f"holdout: {member}\n")
        collect_results(run, folder / str(member))
    assert main(["results", "table", str(folder), "--holdout"]) == 0
    text = capsys.readouterr().out
    assert "| arm | member 0 left out | member 1 left out | mean over the members left out (± 2 s.e.) |" in text
    assert "| nom | -12.00 ± 0.00 | -13.00 ± 0.00 | -12.50 ± 1.00 | -10.00 |" in text
    assert "| oracle_id | not played: it reads its own pool's member ids |" in text
    assert "| tom | -10.00 ± 1.15 | -11.00 ± 1.15 | -10.50 ± 1.00 | -7.00 |" in text
    assert main(["results", "figure", str(folder), "--holdout", "--out", str(tmp_path / "holdout.png")]) == 0
    assert (tmp_path / "holdout.png").is_file()
    (folder / "1" / "pipeline.yaml").write_text((folder / "1" / "pipeline.yaml").read_text().replace("holdout: 1",
                                                                                                    "holdout: 0"))
    assert main(["results", "table", str(folder), "--holdout"]) == 2
    assert "both leave member 0 out" in capsys.readouterr().err
    assert main(["results", "table", str(folder.parent), "--holdout"]) == 2
    assert "holds no results folder of a holdout run" in capsys.readouterr().err
    shutil.rmtree(folder / "1")  # one member so far: its mean over members has no error to give
    assert main(["results", "table", str(folder), "--holdout"]) == 0
    assert "| nom | -12.00 ± 0.00 | -12.00 (one member: no error over members) | -10.00 |" in capsys.readouterr().out


def test_pool_sizes_table_each_arm_against_each_pool_with_the_change_and_draw_it(tmp_path: Path, capsys) -> None:
    five = _collected(make_run_folder(tmp_path / "run5", FINALS), tmp_path / "r" / "five")
    bigger = make_run_folder(tmp_path / "run20", {"nom": [-12.0, -13.0, -14.0], "tom": [-8.0, -9.0, -10.0]})
    results = json.loads((bigger / "results.json").read_text())
    (bigger / "results.json").write_text(json.dumps({**results, "pool": "scripted"}))
    other = _collected(bigger, tmp_path / "r" / "scripted")
    assert main(["results", "table", str(five), "--pool-size", str(other)]) == 0
    out = capsys.readouterr().out
    assert "| return against `thesis` (5 members) | return against `scripted` (5 members) |" in out
    assert "| nom | -10.00 ± 1.15 | -13.00 ± 1.15 | -3.00 ± 1.63 |  |  |" in out
    assert "| tom | -7.00 ± 1.15 | -9.00 ± 1.15 | -2.00 ± 1.63 | 40.0 ± 2.0% | 40.0 ± 2.0% |" in out
    assert "| oracle_id | -4.00 ± 1.15 | not run |  |  |  |" in out
    png = tmp_path / "sizes.png"
    assert main(["results", "figure", str(five), "--pool-size", str(other), "--out", str(png)]) == 0
    assert png.stat().st_size > 0
    for bad in (["--pool-size", str(five)], ["--pool-size", str(other), "--holdout"],
                ["--pool-size", str(tmp_path / "r")]):
        assert main(["results", "table", str(five), *bad]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("vom: error: ") and "\n" not in err


def test_a_figure_of_a_folder_that_played_no_other_pool_is_refused_in_one_line(collected: Path, capsys) -> None:
    assert main(["results", "figure", str(collected), "--out", str(collected / "f.png")]) == 2
    assert "holds no pool played after training" in capsys.readouterr().err
    assert not (collected / "f.png").exists()


def test_collect_refuses_an_unfinished_run_folder(tmp_path: Path, capsys) -> None:
    run = make_run_folder(tmp_path / "run", FINALS)
    (run / "arms" / "nom-s1" / "result.json").unlink()
    assert main(["results", "collect", str(run), str(tmp_path / "dest")]) == 2
    assert "nom-s1 lacks result.json" in capsys.readouterr().err
    assert not (tmp_path / "dest").exists()


def test_generated_doc_blocks_are_rewritten_and_checked(collected: Path, tmp_path: Path) -> None:
    doc = tmp_path / "doc.md"
    command = f"vom results table {collected.parent} --summary"
    doc.write_text(f"before\n<!-- generated by: {command} -->\nstale\n<!-- end generated -->\nafter\n")
    [(found, committed, fresh)] = blocks(doc)
    assert found == command and committed == "stale\n" and fresh == render(collected.parent, summary=True)
    assert update_blocks(doc) == 1
    [(_, committed, fresh)] = blocks(doc)
    assert committed == fresh and doc.read_text().startswith("before\n") and doc.read_text().endswith("after\n")


def test_included_doc_blocks_hold_a_result_files_table_rows(tmp_path: Path) -> None:
    source = tmp_path / "bench.md"
    source.write_text("Machine: ...\nCommand: `python benchmarks/x.py`\n\n| a | b |\n|---|---:|\n| x | 1.0 |\n")
    doc = tmp_path / "doc.md"
    doc.write_text(f"before\n<!-- included from: {source} -->\nstale\n<!-- end included -->\nafter\n")
    [(found, committed, fresh)] = blocks(doc)
    assert found == str(source) and committed == "stale\n" and fresh == "| a | b |\n|---|---:|\n| x | 1.0 |\n"
    assert update_blocks(doc) == 1 and blocks(doc)[0][1] == blocks(doc)[0][2]
    doc.write_text(f"<!-- included from: {tmp_path / 'gone.md'} -->\n<!-- end included -->\n")
    with pytest.raises(VomError, match="an included block's file .*gone.md does not exist"):
        blocks(doc)
