"""Every number of ``report.md`` and ``results.json`` recomputed from the files the arms wrote.

The report is what a reader quotes; these tests rebuild it from the sources (each arm's
``result.json`` and ``metrics.csv``, each model's manifest and history) with the standard library,
so a number that drifts from its source (a wrong seed's file, a s.e. for a 2 s.e., the wrong row
of a log) fails here.
"""

from __future__ import annotations

import csv
import json
import math
import statistics
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from tests.pipeline.conftest import tiny_pipeline
from vom_torchrl.evaluation.identification import identification_from_rollout
from vom_torchrl.pipeline.stages import identify, iicr_against_agent, iicr_from_rollout

#: integration checks: the tiny pipeline, run once for the package; `pytest -m "not slow"` leaves them out
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("pipeline")]

ARMS = {"random": "random", "nom": "nom", "tom": "tom", "grover": "grover", "inference": "inference",
        "inference_ar": "inference"}
SEEDS = (0, 1)


def _rows(run: Path) -> list[dict[str, str]]:
    with (run / "metrics.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def _last(run: Path, metric: str) -> float:
    values = [(int(r["frames"]), float(r["value"])) for r in _rows(run) if r["metric"] == metric]
    return max(values)[1]


def _two_se(values: list[float]) -> float:
    return 2 * statistics.stdev(values) / math.sqrt(len(values))


@pytest.fixture(scope="module")
def report(finished: Path) -> tuple[dict, str]:
    return json.loads((finished / "results.json").read_text()), (finished / "report.md").read_text()


def test_returns_equal_the_arms_final_evaluations(finished: Path, report) -> None:
    results, md = report
    table = results["returns"]
    assert set(table) == set(ARMS)
    stats = {}
    for arm, variant in ARMS.items():
        runs = [finished / "arms" / f"{arm}-s{seed}" for seed in SEEDS]
        finals = [json.loads((run / "result.json").read_text())["final_eval"]["eval/return_mean"] for run in runs]
        # the result is the run's last logged evaluation
        assert finals == pytest.approx([_last(run, "eval/return_mean") for run in runs], rel=1e-5)  # 6 digits
        mean, two_se = sum(finals) / len(finals), _two_se(finals)
        stats[arm] = (mean, two_se)
        assert table[arm]["per_seed"] == finals
        assert table[arm]["mean"] == pytest.approx(mean) and table[arm]["two_se"] == pytest.approx(two_se)
        assert f"| {arm} | {variant} | {mean:.2f} ± {two_se:.2f} | {len(SEEDS)} |" in md
    (nom, nom_e), (tom, tom_e) = stats["nom"], stats["tom"]
    separated = abs(tom - nom) > math.hypot(nom_e, tom_e)
    for arm, (mean, _) in stats.items():
        share = (mean - nom) / (tom - nom) if separated else None
        assert table[arm]["nom_to_tom_share"] == (None if share is None else pytest.approx(share))
        assert table[arm]["nom_to_oracle_id_share"] is None  # no oracle_id arm ran
        row = next(line for line in md.splitlines() if line.startswith(f"| {arm} | {ARMS[arm]} |"))
        assert row.endswith(f"| {'' if share is None else f'{share:.0%}'} |  |")


def test_iicr_equals_the_models_manifest_and_history(finished: Path, report) -> None:
    results, md = report
    for kind in ("vae", "grover"):
        manifest = json.loads((finished / "models" / f"{kind}.json").read_text())
        history = [json.loads(line)
                   for line in (finished / "models" / f"{kind}.history.jsonl").read_text().splitlines()]
        assert history[-1]["step"] == 20  # the last row is the trained model's
        entry = results["iicr"][kind]["held_out"]
        assert entry["per_model"] == [manifest["iicr_held_out"]] == [history[-1]["opponent_model/iicr_held_out"]]
        assert entry["two_se"] == 0.0  # one model, shared by every arm
        assert f"| {kind} | 1 | {manifest['iicr_held_out']:.3f} ± 0.000 |" in md


def test_iicr_against_the_agents_equals_a_replay_of_each_tom_arm(finished: Path, report) -> None:
    """Table 5.3's protocol: the opponents' episodes against each seed's trained TOM agent, played
    again from its checkpoint, give the reported per-seed IICR (sample and mean), and the report's
    mean ± 2 s.e. are recomputed from them."""
    results, md = report
    config = tiny_pipeline(finished)
    replays = [iicr_against_agent(finished / "arms" / f"tom-s{seed}", config.iicr_episodes) for seed in SEEDS]
    for column, values in (("against_agent_sample", [r.iicr_sample for r in replays]),
                           ("against_agent_mean", [r.iicr_mean for r in replays])):
        entry = results["iicr"]["vae"][column]
        assert entry["per_seed"] == values
        assert entry["mean"] == pytest.approx(sum(values) / 2) and entry["two_se"] == pytest.approx(_two_se(values))
    assert all(r.samples.shape[0] == config.iicr_episodes for r in replays)
    assert all(sorted(r.labels.tolist()) == sorted([i % 3 for i in range(config.iicr_episodes)]) for r in replays)
    sample = results["iicr"]["vae"]["against_agent_sample"]
    assert f"| {sample['mean']:.3f} ± {sample['two_se']:.3f} |" in md


def test_iicr_from_rollout_reads_a_seeded_sample_of_the_last_step() -> None:
    """Eq. 5.3 on samples of each episode's *last* embedding: a rollout whose embedding separates
    the opponents only at the last step gives an IICR near 0; earlier steps are never read."""
    episodes, steps = 6, 4
    labels = torch.tensor([0, 1, 2, 0, 1, 2])
    loc = torch.zeros(episodes, steps, 2)
    loc[:, -1] = torch.nn.functional.one_hot(labels, 3)[:, :2].float() * 100
    rollout = TensorDict({"opponent_id": labels.view(-1, 1, 1).expand(episodes, steps, 1),
                          "next": {"embedding": {"loc": loc, "scale": torch.full_like(loc, 0.1)}}},
                         batch_size=[episodes, steps])
    first, again = iicr_from_rollout(rollout, seed=0), iicr_from_rollout(rollout, seed=0)
    assert first.iicr_sample == again.iicr_sample and torch.equal(first.samples, again.samples)
    assert not torch.equal(first.samples, loc[:, -1])  # a sample, not the mean
    assert first.iicr_sample < 0.01 and first.iicr_mean == 0.0
    assert torch.equal(first.labels, labels)


def test_identification_equals_a_replay_of_each_inference_arm(finished: Path, report) -> None:
    """Identification is a deterministic function of a run's checkpoint: played again, each seed's
    accuracy is the reported one; mean and s.e. (one, not two) are recomputed from them, and the KL
    columns from the last rows of the arms' logs."""
    results, md = report
    config = tiny_pipeline(finished)
    for arm in ("inference", "inference_ar"):
        runs = [finished / "arms" / f"{arm}-s{seed}" for seed in SEEDS]
        found = [identify(run, config.identification_episodes, 3) for run in runs]
        accuracies, true_ids = [f.accuracy for f in found], [f.true_id_accuracy for f in found]
        entry = results["identification"][arm]
        assert entry["true_id"]["per_seed"] == true_ids
        true_mean, true_se = sum(true_ids) / 2, _two_se(true_ids) / 2
        assert entry["per_seed"] == accuracies
        assert all(abs(a * 20 - round(a * 20)) < 1e-9 for a in accuracies)  # a share of 20 episodes
        mean, se = sum(accuracies) / 2, _two_se(accuracies) / 2
        assert entry["mean"] == pytest.approx(mean) and entry["se"] == pytest.approx(se)
        kl = sum(_last(run, "inference/kl") for run in runs) / 2
        fresh = sum(_last(run, "inference/kl_collected") for run in runs) / 2
        assert entry["kl_replay"] == pytest.approx(kl) and entry["kl_fresh"] == pytest.approx(fresh)
        assert (f"| {arm} | {100 * mean:.1f} ± {100 * se:.1f}% | {100 * true_mean:.1f} ± {100 * true_se:.1f}% | 2 "
                f"| 33% | 34.9 ± 2.1% | {kl:.2f} / {fresh:.2f} |") in md


def test_header_and_wall_clock_equal_the_config_and_the_runs(finished: Path, report) -> None:
    results, md = report
    assert results["task"] == "speaker_listener" and results["pool"] == "cyclic3"
    assert "seeds [0, 1], 300 frames per run, networks 2×32, 4 updates per 50 frames, batch 32" in md
    dataset = "Dataset: 24 episodes against the"  # 8 per member of the 3-member pool
    assert dataset in md
    minutes = sum(json.loads((run / "result.json").read_text())["wall_clock_s"]
                  for run in (finished / "arms").iterdir()) / 60
    assert f"The training runs took {minutes:.1f} minutes in all" in md
    for stage, seconds in results["wall_clock_s"].items():
        assert f"| {stage} | {seconds:.0f} |" in md


def test_identification_reads_the_last_step_of_each_episode() -> None:
    """Only after the last step do the inference means sit on their opponents' embedding clusters;
    every earlier step (and the pre-step entries) points at the wrong cluster."""
    n, t, z = 9, 4, 2
    ids = torch.arange(n) % 3
    centres = torch.tensor([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    embedding = centres[ids][:, None].expand(n, t, z).clone()
    wrong = centres[(ids + 1) % 3][:, None].expand(n, t, z).clone()
    inferred = wrong.clone()
    inferred[:, -1] = centres[ids] + 0.1
    rollout = TensorDict({
        "opponent_id": ids[:, None, None].expand(n, t, 1),
        ("embedding", "loc"): wrong, ("inference", "loc"): inferred,
        ("next", "embedding", "loc"): embedding, ("next", "inference", "loc"): inferred,
    }, [n, t])
    result = identification_from_rollout(rollout, pool_size=3, seed=0)
    assert result.accuracy == 1.0 and result.true_id_accuracy == 1.0 and torch.equal(result.labels, ids)
    rollout["next", "inference", "loc"] = wrong  # read at any other step, it would find none
    shifted = identification_from_rollout(rollout, pool_size=3, seed=0)
    # every inference embedding sits in the next member's cluster: no agreement with the clustering,
    # yet the clusters still name the members one-to-one, and the Hungarian match finds that
    assert shifted.accuracy == 0.0 and shifted.true_id_accuracy == 1.0


def test_identification_names_the_member_playing_the_last_step_where_members_switch() -> None:
    """With switching members the last-step embedding sits on the member that plays then; the
    member the episode began with is not the label."""
    n, t = 9, 4
    first, now = torch.arange(n) % 3, torch.arange(n) // 3  # every (first, now) pair once
    centres = torch.tensor([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    at_end = (centres[now] + 0.1)[:, None].expand(n, t, 2).clone()
    playing = torch.cat([first[:, None].expand(n, t - 1), now[:, None]], 1)[..., None]
    rollout = TensorDict({"opponent_id": playing, ("next", "embedding", "loc"): at_end,
                          ("next", "inference", "loc"): at_end}, [n, t])
    result = identification_from_rollout(rollout, pool_size=3, seed=0)
    assert torch.equal(result.labels, now) and result.true_id_accuracy == 1.0  # against `first`: 1/3
