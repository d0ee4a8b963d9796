"""The run folder's ``report.md`` and ``results.json``: chapter 5's tables and figures for one task.

* returns: final greedy return per arm (mean and two standard errors over seeds) and the share of
  the NOM -> TOM gap each arm closes; curves as figures 5.3 (TOM vs Grover), 5.4 (inference vs TOM
  vs NOM vs random) and 5.5 (the inference-input ablation);
* embeddings: the held-out IICR of each embedding network (eq. 5.3, table 5.3) and PCA plots
  coloured by opponent (figure 5.2);
* identification: table 5.4 for every inference arm (mean and standard error over seeds).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import torch

from vom_torchrl.data.opponent_dataset import OpponentDataset
from vom_torchrl.evaluation.curves import mean_and_2se, plot_embeddings, plot_return_curves
from vom_torchrl.evaluation.eval_pool_table import eval_pool_table, plus_minus
from vom_torchrl.evaluation.metrics import gap_share, pca_2d
from vom_torchrl.io import atomic_write_text
from vom_torchrl.opponents.pool import OpponentPool
from vom_torchrl.pipeline.config import PipelineConfig
from vom_torchrl.evaluation.identification import Identification
from vom_torchrl.pipeline.stages import AgainstAgent, Job, ModelSummary
from vom_torchrl.training.logger import metric_series

#: thesis table 5.3 (IICR of the embedding network, held-out trajectories)
THESIS_IICR = {"speaker_listener": 10.492, "double_speaker_listener": 0.835, "predator_prey": 0.889, "spread": 0.953}
#: thesis table 5.4 (inference network identification accuracy, mean and standard error)
THESIS_IDENTIFICATION = {"speaker_listener": (0.349, 0.021), "double_speaker_listener": (0.333, 0.015),
                         "predator_prey": (0.510, 0.014), "spread": (0.412, 0.022)}
#: the return figures of chapter 5, by the arms they compare
FIGURES = {
    "returns_tom_vs_grover": ("Figure 5.3: VAE embedding (TOM) vs Grover et al. 2018", ("tom", "grover")),
    "returns_inference": ("Figure 5.4: inference vs TOM, NOM and random",
                          ("oracle_id", "tom", "inference", "nom", "random")),
}


@dataclass
class PipelineResults:
    config: PipelineConfig
    out: Path
    pool: OpponentPool
    dataset: OpponentDataset
    models: dict[str, ModelSummary]
    jobs: list[Job]
    runs: dict[str, dict]  # job name -> the run's result.json
    identified: dict[str, Identification]  # job name -> table 5.4 for that inference run
    against_agent: dict[str, AgainstAgent]  # job name -> table 5.3 against that trained agent
    stages: dict[str, float]  # stage -> wall clock (s)
    evaluated: dict[str, dict[str, dict]]  # eval pool -> job name -> its eval.json (stage 5)


def _arm_seeds(results: PipelineResults) -> dict[str, list[Job]]:
    arms: dict[str, list[Job]] = {}
    for job in results.jobs:
        arms.setdefault(job.arm, []).append(job)
    return arms


def _data_notes(results: PipelineResults) -> str:
    """What extra data an arm trained on that its frame count does not say (each variant's note)."""
    notes: dict[str, list[str]] = {}
    for job in results.jobs:
        note = job.variant.report_note()
        if note:
            notes.setdefault(note, []).append(job.arm)
    return "".join(f" Arm{'s' if len(set(arms)) > 1 else ''} {', '.join(dict.fromkeys(arms))}: {note}."
                   for note, arms in notes.items())


def _share_of(stats: dict[str, tuple[float, float]], floor: str, ceiling: str) -> dict[str, float] | None:
    """Each arm's share of the floor → ceiling gap (:func:`gap_share`); None without both ends or
    an open gap."""
    if floor not in stats or ceiling not in stats:
        return None
    shares = {arm: gap_share(mean, stats[floor], stats[ceiling]) for arm, (mean, _) in stats.items()}
    return None if None in shares.values() else cast(dict[str, float], shares)


def returns_table(results: PipelineResults) -> tuple[str, dict]:
    arms = _arm_seeds(results)
    finals = {arm: [results.runs[j.name]["final_eval"]["eval/return_mean"] for j in jobs] for arm, jobs in arms.items()}
    stats = {arm: mean_and_2se(values) for arm, values in finals.items()}
    to_tom, to_oracle = _share_of(stats, "nom", "tom"), _share_of(stats, "nom", "oracle_id")
    lines = ["| arm | variant | final greedy return (mean ± 2 s.e.) | seeds | share of the NOM → TOM gap | "
             "share of the NOM → oracle-id gap |", "|---|---|---:|---:|---:|---:|"]
    table = {}
    for arm, (mean, err) in stats.items():
        shares = [None if s is None else s[arm] for s in (to_tom, to_oracle)]
        table[arm] = {"mean": mean, "two_se": err, "per_seed": finals[arm], "nom_to_tom_share": shares[0],
                      "nom_to_oracle_id_share": shares[1]}
        cells = " | ".join("" if v is None else f"{v:.0%}" for v in shares)
        variant = arms[arm][0].config.variant
        lines.append(f"| {arm} | {variant} | {plus_minus(mean, err)} | {len(finals[arm])} | {cells} |")
    return "\n".join(lines) + "\n", table


def embedding_table(results: PipelineResults) -> tuple[str, dict]:
    """Table 5.3 per kind of embedding network, mean ± 2 s.e. over its models (one per learner
    seed, or the one all share): on the dataset's held-out episodes against the reference learner,
    and, as the thesis measured it, on episodes against the trained ``iicr_arm`` agents."""
    task = results.pool.task.name
    by_kind: dict[str, list[ModelSummary]] = {}
    for model in results.models.values():
        by_kind.setdefault(model.kind, []).append(model)
    against = list(results.against_agent.values())
    arm = results.config.iicr_arm
    lines = ["| embedding network | models | held-out IICR, against the reference learner (mean) | "
             f"IICR against the trained {arm} agents, last-step sample (table 5.3's protocol) | "
             "the same, last-step mean | thesis, table 5.3 |", "|---|---:|---:|---:|---:|---:|"]
    table = {}
    for kind, models in by_kind.items():
        held_out = mean_and_2se([m.iicr_held_out for m in models])
        row: dict[str, Any] = {"models": len(models), "held_out": {"mean": held_out[0], "two_se": held_out[1],
                                                                   "per_model": [m.iicr_held_out for m in models]}}
        sample = mean = ""
        if kind == "vae" and against:
            for name, values in (("against_agent_sample", [a.iicr_sample for a in against]),
                                 ("against_agent_mean", [a.iicr_mean for a in against])):
                m, e = mean_and_2se(values)
                row[name] = {"mean": m, "two_se": e, "per_seed": values}
            sample = plus_minus(row["against_agent_sample"]["mean"], row["against_agent_sample"]["two_se"], 3)
            mean = plus_minus(row["against_agent_mean"]["mean"], row["against_agent_mean"]["two_se"], 3)
        table[kind] = row
        thesis = f"{THESIS_IICR[task]:.3f}" if kind == "vae" else ""
        lines.append(f"| {kind} | {len(models)} | {plus_minus(*held_out, 3)} | {sample} | {mean} | {thesis} |")
    return "\n".join(lines) + "\n", table


def _run_dir(job: Job) -> Path:
    return Path(job.run_dir)


def _last(run_dir: Path, metric: str) -> float:
    _, values = metric_series(run_dir / "metrics.csv", metric)
    return values[-1] if values else float("nan")


def identification_table(results: PipelineResults) -> tuple[str, dict]:
    """Table 5.4, beside the inference network's KL on its replay and on freshly collected episodes:
    a training KL far below the collected one means it memorises its replay instead of inferring."""
    task = results.pool.task.name
    by_arm: dict[str, list[Job]] = {}
    for job in results.jobs:
        if job.name in results.identified:
            by_arm.setdefault(job.arm, []).append(job)
    thesis_mean, thesis_se = THESIS_IDENTIFICATION[task]
    thesis = plus_minus(100 * thesis_mean, 100 * thesis_se, digits=1) + "%"
    lines = [f"| inference arm | agreement with the embedding network's k-means cluster (table 5.4's measure; mean ± "
             f"s.e., {results.config.identification_episodes} episodes per seed) | true-id accuracy, clusters matched "
             f"to members (Hungarian) | seeds | chance (1/k) | thesis, table 5.4 | final KL on replay / on fresh "
             f"episodes |", "|---|---:|---:|---:|---:|---:|---:|"]
    table = {}
    for arm, jobs in by_arm.items():
        values = [results.identified[j.name].accuracy for j in jobs]
        true_values = [results.identified[j.name].true_id_accuracy for j in jobs]
        true_mean, true_two_se = mean_and_2se(true_values)
        row: dict[str, Any] = {"per_seed": values,
                               "true_id": {"mean": true_mean, "se": true_two_se / 2, "per_seed": true_values}}
        agreement = kl = ""
        if None not in values:  # an arm without an embedding network has no table 5.4 agreement and no KL to it
            mean, two_se = mean_and_2se(cast(list[float], values))
            trained = sum(_last(_run_dir(j), "inference/kl") for j in jobs) / len(jobs)
            fresh = sum(_last(_run_dir(j), "inference/kl_collected") for j in jobs) / len(jobs)
            row.update({"mean": mean, "se": two_se / 2, "kl_replay": trained, "kl_fresh": fresh})
            agreement, kl = f"{plus_minus(100 * mean, 50 * two_se, 1)}%", f"{trained:.2f} / {fresh:.2f}"
        table[arm] = row
        lines.append(f"| {arm} | {agreement} | {plus_minus(100 * true_mean, 50 * true_two_se, 1)}% "
                     f"| {len(values)} | {1 / len(results.pool):.0%} | {thesis} | {kl} |")
    return "\n".join(lines) + "\n", table


def eval_pool_tables(results: PipelineResults) -> tuple[str, dict]:
    """Stage 5: one table per eval pool, every arm's greedy return there (the mean over seeds of
    each seed's mean) beside its return against its own pool; the true-id accuracy for arms that
    infer their opponent, where the pool has two members or more to tell apart."""
    arms, blocks = _arm_seeds(results), []
    table: dict[str, dict[str, dict[str, Any]]] = {}
    for name, games in results.evaluated.items():
        members = next(iter(games.values()))["members"] if games else 0
        table[name] = {}
        for arm, jobs in arms.items():
            played = [games[j.name] for j in jobs if j.name in games]
            if not played:
                continue
            there = mean_and_2se([g["return"][0] for g in played])
            own = mean_and_2se([results.runs[j.name]["final_eval"]["eval/return_mean"] for j in jobs])
            ids = [g["identification"]["true_id_accuracy"] for g in played if "identification" in g]
            identified = mean_and_2se(ids) if ids and members > 1 else None
            table[name][arm] = {"mean": there[0], "two_se": there[1], "per_seed": [g["return"][0] for g in played],
                                "own_pool": list(own),
                                "true_id_accuracy": None if identified is None else list(identified)}
        about = (f"{members} member{'s' if members != 1 else ''}, "
                 f"{results.config.eval_pool_episodes} greedy episodes per member and seed")
        blocks.append(eval_pool_table(name, table[name], list(arms), about))
    return "\n".join(blocks), table


def _figures(results: PipelineResults) -> list[tuple[str, Path]]:
    from vom_torchrl.pretraining.references import reference_returns

    arms = _arm_seeds(results)
    curves = {arm: [metric_series(_run_dir(j) / "metrics.csv", "eval/return_mean") for j in jobs]
              for arm, jobs in arms.items()}
    references = reference_returns(results.jobs[0].config)
    figures_dir = results.out / "figures"
    task = results.pool.task.name
    made = []
    groups = {name: (title, [a for a in wanted if a in curves]) for name, (title, wanted) in FIGURES.items()}
    ablation = [arm for arm, jobs in arms.items() if jobs[0].variant.identifies]
    groups["returns_ablation"] = ("Figure 5.5: what the inference network reads", ablation)
    groups["returns_all"] = ("Every arm", list(curves))
    for name, (title, chosen) in groups.items():
        if len(chosen) < 2 and name != "returns_all":
            continue
        path = plot_return_curves({a: curves[a] for a in chosen}, references, figures_dir / f"{name}.png",
                                  f"{task}: {title}")
        made.append((title, path))
    shown_kinds = set()
    for model in results.models.values():
        if model.kind in shown_kinds:
            continue
        shown_kinds.add(model.kind)
        kind = model.kind
        path = plot_embeddings(pca_2d(model.held_out_embeddings), model.held_out_labels,
                               figures_dir / f"pca_{kind}.png",
                               f"Figure 5.2: {kind} embeddings of held-out episodes (PCA)")
        made.append((f"PCA of the {kind} embeddings (held-out episodes, last step)", path))
    for name, agent in list(results.against_agent.items())[:1]:
        path = plot_embeddings(pca_2d(agent.samples), agent.labels, figures_dir / "pca_against_agent.png",
                               f"Figure 5.2: VAE samples against the trained {name} agent (PCA)")
        made.append((f"PCA of the VAE's last-step samples against the trained {name} agent (figure 5.2's protocol)",
                     path))
    shown = set()
    for job in results.jobs:
        if job.name in results.identified and job.arm not in shown:
            shown.add(job.arm)
            found = results.identified[job.name]
            path = plot_embeddings(pca_2d(torch.cat([found.embeddings, found.inferred]))[len(found.embeddings):],
                                   found.labels, figures_dir / f"pca_{job.name}.png",
                                   f"{job.name}: inference embeddings (PCA of the embedding space)")
            made.append((f"{job.name}: inference embeddings at the last step, in the embedding network's PCA", path))
    return made


def write_report(results: PipelineResults) -> Path:
    """``report.md`` (what a reader opens) and ``results.json`` (what ``vom results`` reads), from
    the same tables."""
    config, out = results.config, results.out
    task = results.pool.task.name
    returns_md, returns = returns_table(results)
    embedding_md, embeddings = embedding_table(results)
    identification_md, identification = identification_table(results)
    evaluated_md, evaluated = eval_pool_tables(results)
    train = config.train
    lines = [
        *_header(results),
        "## Returns",
        "",
        returns_md,
        "Final greedy return: the last evaluation of each run "
        f"({train.eval_episodes} episodes, opponents spread evenly over the pool). A share of a gap is "
        "(arm − NOM) / (TOM − NOM), or over oracle-id − NOM (the available gap: what knowing the opponent's "
        "id gives), left blank where the two ends differ by less than two standard errors.",
        "",
        "## Embeddings",
        "",
        embedding_md,
        "Last-step embeddings (the VAE's mean, Grover's point); below 1 means the opponents are "
        "separated. The held-out column reads the dataset's held-out episodes, played against the "
        "reference learner the networks trained against; the thesis's table 5.3 reads episodes "
        f"against its trained agents: here {results.config.iicr_episodes} greedy episodes against each "
        f"seed's `{results.config.iicr_arm}` agent, with that seed's VAE, on one sample of each "
        "episode's last-step embedding (the mean-based number beside it).",
        "",
        "## Opponent identification",
        "",
        identification_md if identification else "No inference arm ran.\n",
        "k-means with k = pool size on the embedding network's last-step embeddings; an episode counts "
        "when its inference embedding lands in the cluster of its true embedding (table 5.4's measure). The "
        "true-id accuracy matches each cluster to one member by the Hungarian assignment and counts the episodes "
        "whose inference embedding's cluster names the member that played.",
        "",
        *(["## Against other pools", "", evaluated_md,
            "Each trained agent as it is (its networks, its embedding and inference networks) against members "
            "it may not have met (`eval_pools`, `holdout`; `vom eval` plays one run the same way). The file of "
            "each game is `eval_pools/POOL/ARM-sSEED.json`.", ""] if results.evaluated else []),
        *_closing(results),
    ]
    summary = {"task": task, "pool": results.pool.name, "returns": returns, "iicr": embeddings,
               "identification": identification, **({"eval_pools": evaluated} if evaluated else {}),
               "wall_clock_s": results.stages}
    atomic_write_text(out / "results.json", json.dumps(summary, indent=2) + "\n")
    return Path(atomic_write_text(out / "report.md", "\n".join(lines)))


def _header(results: PipelineResults) -> list[str]:
    """The report's title and the paragraph that says what was run."""
    config = results.config
    task, train = results.pool.task.name, config.train
    return [
        f"# {task}: variational opponent modelling, every variant side by side",
        "",
        f"Pool `{results.pool.name}` ({len(results.pool)} members, kind `{results.pool.kind}`), backend "
        f"`{train.backend}`, seeds {list(config.seeds)}, {train.total_frames} frames per run, networks "
        f"{train.depth}×{train.width}, {train.updates_per_batch} updates per {train.frames_per_batch} frames, "
        f"batch {train.batch_size}. Dataset: {results.dataset.episodes.shape[0]} episodes against the "
        f"{results.dataset.learner} ({int(results.dataset.held_out.sum())} held out).{_data_notes(results)} "
        "The resolved config is `pipeline.yaml`; running the same `vom run` again reuses everything here.",
        "",
    ]


def _closing(results: PipelineResults) -> list[str]:
    """The figures and the wall clock."""
    config, out = results.config, results.out
    figures = _figures(results)
    return [
        "## Figures",
        "",
        *[f"**{title}**\n\n![{title}]({path.relative_to(out)})\n" for title, path in figures],
        "## Wall clock",
        "",
        "| stage | seconds in this call (reused work takes none) |",
        "|---|---:|",
        *[f"| {stage} | {seconds:.0f} |" for stage, seconds in results.stages.items()],
        "",
        f"The training runs took {sum(r['wall_clock_s'] for r in results.runs.values()) / 60:.1f} minutes in all "
        f"(each its own `result.json`), {config.jobs} at a time.",
        "",
    ]
