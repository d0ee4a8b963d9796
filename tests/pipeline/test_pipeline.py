"""The main job end to end on a tiny budget: every stage, the report, resuming, and bad input."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from tests.pipeline.conftest import tiny_pipeline
from vom_torchrl.errors import VomError
from vom_torchrl.pipeline.config import PipelineConfig
from vom_torchrl.pipeline.run import arm_config, plan, run_pipeline
from vom_torchrl.tasks import get_task
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.variants import get_variant

#: integration checks: the tiny pipeline, run once for the package; `pytest -m "not slow"` leaves them out
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("pipeline")]


def test_report_has_every_table_and_figure(finished: Path) -> None:
    report = (finished / "report.md").read_text()
    for heading in ("## Returns", "## Embeddings", "## Opponent identification", "## Figures", "## Wall clock"):
        assert heading in report
    for arm in ("random", "nom", "tom", "grover", "inference", "inference_ar"):
        assert f"| {arm} |" in report
    assert ("Arms inference, inference_ar: the inference network starts from 4 random-learner episodes against the "
            "pool, trained on 2 times before the first frame") in report
    figures = {p.name for p in (finished / "figures").iterdir()}
    assert {"returns_tom_vs_grover.png", "returns_inference.png", "returns_ablation.png", "returns_all.png",
            "pca_vae.png", "pca_grover.png", "pca_inference-s0.png", "pca_inference_ar-s0.png"} <= figures
    for name in figures:
        assert f"figures/{name}" in report
    results = json.loads((finished / "results.json").read_text())
    assert set(results["returns"]) == {"random", "nom", "tom", "grover", "inference", "inference_ar"}
    assert all(len(arm["per_seed"]) == 2 for arm in results["returns"].values())
    assert set(results["iicr"]) == {"vae", "grover"}
    assert set(results["iicr"]["vae"]) == {"models", "held_out", "against_agent_sample", "against_agent_mean"}
    assert "pca_against_agent.png" in figures
    assert set(results["identification"]) == {"inference", "inference_ar"}
    # the numbers themselves are recomputed from the arms' files in test_report_consistency.py


def test_a_second_call_reuses_every_stage(finished: Path) -> None:
    before = json.loads((finished / "results.json").read_text())
    stamps = {p: p.stat().st_mtime_ns for p in finished.rglob("checkpoint.pt")}
    run_pipeline(tiny_pipeline(finished))
    after = json.loads((finished / "results.json").read_text())
    assert after["returns"] == before["returns"] and after["identification"] == before["identification"]
    assert all(p.stat().st_mtime_ns == stamp for p, stamp in stamps.items())  # nothing was retrained


def test_a_killed_arm_resumes_to_the_same_numbers(finished: Path, tmp_path: Path) -> None:
    """An arm cut after its first checkpoint (150 of 300 frames) ends where the uninterrupted
    pipeline did: the arm is replaced by one that ran its first segment only, then resumed."""
    import shutil

    import torch

    from vom_torchrl.train.run import train
    from vom_torchrl.training.loop import CHECKPOINT, RESULT

    out = tmp_path / "again"
    shutil.copytree(finished, out)
    config = tiny_pipeline(out, arms=["tom"], seeds=[1])
    (job,) = plan(config, get_task(config.task), out, config.pool_name())
    arm = Path(job.config.run_dir)
    shutil.rmtree(arm)
    train(replace(job.config, total_frames=job.config.checkpoint_every))
    (arm / RESULT).unlink()  # as if killed after its first checkpoint, before it finished
    assert torch.load(arm / CHECKPOINT, weights_only=True)["frames"] == 150 < job.config.total_frames
    run_pipeline(config)
    ours = json.loads((arm / RESULT).read_text())
    theirs = json.loads((finished / "arms" / "tom-s1" / RESULT).read_text())
    assert ours["frames"] == theirs["frames"] == 300 and ours["final_eval"] == theirs["final_eval"]
    a = torch.load(arm / CHECKPOINT, weights_only=True)["learners"]["policy"]["loss"]
    b = torch.load(finished / "arms" / "tom-s1" / CHECKPOINT, weights_only=True)["learners"]["policy"]["loss"]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_bad_input(tmp_path: Path, finished: Path) -> None:
    with pytest.raises(VomError, match="unknown arm 'tomm'; known arms: random, nom"):
        run_pipeline(tiny_pipeline(tmp_path / "a", arms=["tomm"]))
    with pytest.raises(VomError, match="arm 'bad': .*lr_actr"):
        arm_config(tiny_pipeline(tmp_path / "b", define_arms={"bad": {"variant": "nom", "lr_actr": 1.0}}), "bad")
    with pytest.raises(VomError, match="jobs must be at least 1"):
        run_pipeline(tiny_pipeline(tmp_path / "c", jobs=0))
    with pytest.raises(VomError, match="seeds lists 0 more than once"):
        run_pipeline(tiny_pipeline(tmp_path / "c", seeds=[0, 0]))
    with pytest.raises(VomError, match="arms lists nom more than once"):
        run_pipeline(tiny_pipeline(tmp_path / "c", arms=["nom", "tom", "nom"]))
    from vom_torchrl.io import folder_lock

    with folder_lock(finished, "pipeline folder"), pytest.raises(VomError, match="pipeline folder .* is in use"):
        run_pipeline(tiny_pipeline(finished))
    with pytest.raises(VomError, match="inference.inputs may hold only observation, action, reward"):
        run_pipeline(tiny_pipeline(tmp_path / "d", arms=["peek"], define_arms={
            "peek": {"variant": "inference", "variant_settings": {"inference": {"inputs": ["opponent_action"]}}}}))
    with pytest.raises(VomError, match="variant_settings.inference: .*warm_strat"):
        run_pipeline(tiny_pipeline(tmp_path / "e", arms=["typo"], define_arms={
            "typo": {"variant": "inference", "variant_settings": {"inference": {"warm_strat": 4}}}}))
    with pytest.raises(VomError, match="variant_settings for unknown variants 'infrence'"):
        run_pipeline(tiny_pipeline(tmp_path / "f", arms=["typo"], define_arms={
            "typo": {"variant": "nom", "variant_settings": {"infrence": {}}}}))
    with pytest.raises(VomError, match=r"dataset.safetensors was made with other settings "
                                       r"\(pool: 'cyclic3' -> 'scripted'; pool_digest"):
        run_pipeline(tiny_pipeline(finished, pool="scripted", arms=["nom"], seeds=[5]))
    with pytest.raises(VomError, match=r"arms/nom-s0 holds a run trained with other settings "
                                       r"\(pool: 'cyclic3' -> 'scripted'\)"):
        run_pipeline(tiny_pipeline(finished, pool="scripted", arms=["nom"]))
    # a finished arm is reused only if it was trained with the settings asked for now
    faster = replace(tiny_pipeline(finished).train, lr_actor=2e-4)
    with pytest.raises(VomError, match=r"arms/nom-s0 holds a run trained with other settings "
                                       r"\(lr_actor: 0.0001 -> 0.0002\)"):
        run_pipeline(tiny_pipeline(finished, arms=["nom"], train=faster))


def test_stages_one_and_two_are_reused_only_with_their_settings(finished: Path) -> None:
    """A dataset or an embedding network made with other settings, or against a pool whose members
    changed under the same name, is refused before anything in the folder is written."""
    from vom_torchrl.opponents.pool import OpponentPool
    from vom_torchrl.pipeline.stages import dataset_settings, refuse_changed_stages

    written = (finished / "pipeline.yaml").read_bytes()
    with pytest.raises(VomError, match=r"dataset.safetensors was made with other settings "
                                       r"\(dataset_episodes: 8 -> 9\)"):
        run_pipeline(tiny_pipeline(finished, dataset_episodes=9))
    with pytest.raises(VomError, match=r"held_out_fraction: 0.2 -> 0.3"):
        run_pipeline(tiny_pipeline(finished, held_out_fraction=0.3))
    model = replace(tiny_pipeline(finished).opponent_model, steps=21)
    with pytest.raises(VomError, match=r"models/(vae|grover).safetensors was made with other settings "
                                       r"\(opponent_model.steps: 20 -> 21\)"):
        run_pipeline(tiny_pipeline(finished, opponent_model=model))
    assert (finished / "pipeline.yaml").read_bytes() == written
    pool = OpponentPool.shipped(get_task("speaker_listener"), "cyclic3")
    same_name = OpponentPool(pool.task, pool.kind, {"code": pool.params["code"].roll(1, 0)}, pool.members,
                             pool.command, name=pool.name)
    with pytest.raises(VomError, match=r"pool_digest: 'sha256:\w+' -> 'sha256:\w+'"):
        refuse_changed_stages(finished, dataset_settings(same_name, "vmas", 8, 0.2), {})
    refuse_changed_stages(finished, dataset_settings(pool, "vmas", 8, 0.2), {})  # the pool it was made with


def test_a_user_defined_arm(tmp_path: Path) -> None:
    config = tiny_pipeline(tmp_path, define_arms={"tom_slow": {"variant": "tom", "lr_actor": 1e-5}})
    assert arm_config(config, "tom_slow").lr_actor == 1e-5
    assert arm_config(config, "inference_o").variant_settings["inference"]["inputs"] == ["observation"]
    # the arm's settings merge over the shared ones: the warm start of `train` stays
    assert arm_config(config, "inference_o").variant_settings["inference"]["warm_start_episodes"] == 4
    critics = arm_config(config, "inference_vae_critics").variant_settings["inference"]
    assert (critics["critic_input"], critics["target_network"]) == ("embedding", False)


def test_the_embedded_default_is_the_shipped_quick_recipe() -> None:
    """One source of truth: ``vom run``'s default is read from the packaged run_quick.yaml, and a
    recipe goes on top of it, changing only what it names."""
    from vom_torchrl.pipeline.config import QUICK_DEFAULT, pipeline_config

    default = pipeline_config()
    assert pipeline_config(QUICK_DEFAULT) == default
    assert (default.train.total_frames, default.train.num_envs, default.train.depth,
            default.opponent_model.steps) == (160_000, 100, 3, 600)
    inference = default.train.variant_settings["inference"]
    assert (inference["warm_start_episodes"], inference["critic_input"]) == (10_000, "embedding")
    # the results recipe keeps the networks and pins the schedule its README tables were made with
    results = pipeline_config(Path(__file__).parents[2] / "recipes" / "run_results.yaml")
    assert results.pool == "scripted" and results.train.depth == default.train.depth
    assert (results.train.total_frames, results.train.num_envs) == (30_000, 10)
    assert results.train.variant_settings["inference"]["critic_input"] == "inference"


def test_run_command_bad_input_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    from vom_torchrl.cli import main

    for argv, message in [(["run", "chess"], "unknown task 'chess'"),
                          (["run", "arms=[nom]", "train.lr_actr=1"], "Key 'lr_actr' not in 'TrainConfig'"),
                          (["run", "spread", "pool=cyclic3"], "no shipped pool 'cyclic3' for task spread"),
                          # overrides after an option still count as overrides
                          (["run", "spread", "--config", str(Path(__file__).parents[2] / "recipes" / "run_quick.yaml"),
                            "arms=[nomm]"], "unknown arm 'nomm'")]:
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("vom: error: ") and message in err and "\n" not in err


def test_gap_shares_only_where_the_seeds_separate_tom_from_nom() -> None:
    from vom_torchrl.pipeline.report import PipelineResults, returns_table
    from vom_torchrl.pipeline.stages import Job

    def results(finals: dict[str, list[float]]) -> PipelineResults:
        jobs = [Job(arm, seed, TrainConfig(variant=arm), get_variant(TrainConfig(variant=arm)))
                for arm, values in finals.items() for seed in range(len(values))]
        runs = {f"{arm}-s{seed}": {"final_eval": {"eval/return_mean": v}}
                for arm, values in finals.items() for seed, v in enumerate(values)}
        return PipelineResults(PipelineConfig(), Path("."), None, None, {}, jobs, runs, {}, {}, {}, {})

    _, table = returns_table(results({"nom": [-10.0, -11.0, -12.0], "tom": [-4.0, -5.0, -6.0],
                                      "inference": [-7.0, -8.0, -9.0]}))
    assert table["inference"]["nom_to_tom_share"] == pytest.approx(0.5)
    assert table["tom"]["two_se"] == pytest.approx(2 * 1.0 / 3 ** 0.5)
    _, table = returns_table(results({"nom": [-10.0, -11.0, -12.0], "tom": [-9.0, -11.0, -13.0]}))
    assert table["tom"]["nom_to_tom_share"] is None
