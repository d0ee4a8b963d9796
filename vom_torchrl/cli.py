"""The ``vom`` command."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable

from vom_torchrl.errors import VomError, bounded


def _cmd_tasks(args: argparse.Namespace) -> None:
    from vom_torchrl.tasks import TASKS

    print("| task | learner | opponents | learner obs | learner action heads | opponent obs "
          "| opponent action heads | steps |")
    print("|---|---|---|---|---|---|---|---|")
    for t in TASKS.values():
        print(
            f"| {t.name} | {t.learner} | {', '.join(t.opponents)} | {t.learner_obs_dim} | "
            f"{'+'.join(map(str, t.learner_action_heads))} | {t.opponent_obs_dim} | "
            f"{'+'.join(map(str, t.opponent_action_heads))} | {t.episode_length} |"
        )
    print()
    for t in TASKS.values():
        print(f"{t.name}: {t.description}")


def _cmd_tour(args: argparse.Namespace) -> None:
    from vom_torchrl.config import load_config
    from vom_torchrl.tour import TourConfig, returns_table, run_tour

    config = load_config(TourConfig(), args.config, args.overrides)
    rows = run_tour(config)
    print()
    print("Mean return of a random learner (± 2 standard errors) against each pool member")
    print()
    print(returns_table(rows), end="")


def _cmd_train(args: argparse.Namespace) -> None:
    from vom_torchrl.config import load_config
    from vom_torchrl.train.run import train
    from vom_torchrl.training.config import TrainConfig

    result = train(load_config(TrainConfig(), args.config, args.overrides), resume=args.resume)
    print(f"run {result.run_dir}: {result.frames} frames, {result.updates} updates, {result.wall_clock_s:.0f} s")
    print(f"final greedy return: {result.final_eval['eval/return_mean']:.3f}")


def _cmd_run(args: argparse.Namespace) -> None:
    from vom_torchrl.pipeline.config import pipeline_config
    from vom_torchrl.pipeline.run import run_pipeline

    task, overrides = args.task, list(args.overrides)
    if "=" in task:  # `vom run key=value ...`: the task was left at its default
        task, overrides = "speaker_listener", [task, *overrides]
    config = pipeline_config(args.config, [f"task={task}", *overrides])
    report = run_pipeline(config)
    print(f"wrote {report}")
    print()
    print(report.read_text().split("## Figures")[0], end="")


def _cmd_eval(args: argparse.Namespace) -> None:
    from vom_torchrl.config import load_config
    from vom_torchrl.eval.config import EvalConfig
    from vom_torchrl.eval.run import evaluate_run, summary

    path, result = evaluate_run(load_config(EvalConfig(), None, [f"run_dir={args.run_dir}", *args.overrides]))
    print(f"wrote {path}")
    print(summary(result), end="")


def _cmd_cross_play(args: argparse.Namespace) -> None:
    from vom_torchrl.crossplay.config import cross_play_config
    from vom_torchrl.crossplay.run import run_cross_play

    report = run_cross_play(cross_play_config(args.config, [f"task={args.task}", *args.overrides]))
    print(f"wrote {report}, {report.with_suffix('.json')} and {report.with_suffix('.png')}")
    print()
    print(report.read_text(), end="")


def _cmd_select_pool(args: argparse.Namespace) -> None:
    from vom_torchrl.config import load_config
    from vom_torchrl.crossplay.select import SelectPoolConfig, select_pool, selection_summary

    chosen, manifest = select_pool(load_config(SelectPoolConfig(), None, [f"cross_play={args.cross_play}",
                                                                          *args.overrides]))
    print(selection_summary(chosen), end="")
    print(f"pool accepted and written to {manifest}")


def _cmd_sweep(args: argparse.Namespace) -> None:
    from vom_torchrl.sweep.config import sweep_config
    from vom_torchrl.sweep.run import run_sweep

    table = run_sweep(sweep_config(args.sweep, args.overrides))
    print(f"wrote {table} and {table.with_name('sweep.png')}")
    print(table.read_text(), end="")


def _cmd_pretrain_pool(args: argparse.Namespace) -> int:
    from pathlib import Path

    from vom_torchrl.opponents.pool import SHIPPED_POOLS, OpponentPool
    from vom_torchrl.pretraining.maddpg import pool_config, pretrain_pool
    from vom_torchrl.pretraining.report import acceptance_table, agreement_summary
    from vom_torchrl.tasks import get_task

    config = pool_config(args.config, [f"task={args.task}", *args.overrides])
    pool_dir = Path(args.pool_dir) if args.pool_dir else SHIPPED_POOLS
    extend = OpponentPool.shipped(get_task(config.task), args.extend) if args.extend else None
    verdict = pretrain_pool(config, args.seeds, Path(args.runs), pool_dir, args.name, extend)
    kept = [f"{args.extend} {m['id']} (seed {m.get('seed')})" for m in extend.members] if extend else []
    print(acceptance_table(verdict, [*kept, *(f"seed {s}" for s in args.seeds)]), end="")
    print(agreement_summary(verdict["agreement"]))
    if not verdict["written"]:
        why = "not every member is competent" if not verdict["accepted"] else "two members act alike"
        print(f"pool for {config.task} NOT accepted: {why}; nothing written")
        return 1
    print(f"pool accepted and written to {pool_dir / config.task}")
    return 0


def _cmd_pool_report(args: argparse.Namespace) -> None:
    from pathlib import Path

    from vom_torchrl.io import atomic_write_text
    from vom_torchrl.pretraining.report import shipped_pools_report
    from vom_torchrl.results.cross_play import POOL_MATRICES, cross_play_section, render_cross_play
    from vom_torchrl.results.doc_blocks import update_blocks

    text = shipped_pools_report(args.episodes)
    if args.out:  # the acceptance tables, then the committed cross-play matrices' generated block
        atomic_write_text(Path(args.out), text + cross_play_section())
        update_blocks(Path(args.out))
        print(f"wrote {args.out}")
    else:
        print(text + (render_cross_play(Path(POOL_MATRICES)) if Path(POOL_MATRICES).is_dir() else ""), end="")


def _cmd_plot(args: argparse.Namespace) -> None:
    from pathlib import Path

    from vom_torchrl.config import load_saved_config
    from vom_torchrl.evaluation.curves import plot_return_curves
    from vom_torchrl.pretraining.references import reference_returns
    from vom_torchrl.training.config import TrainConfig
    from vom_torchrl.training.logger import metric_series

    curves, configs = {}, []
    for run_dir in map(Path, args.runs):
        if not (run_dir / "metrics.csv").is_file():
            raise VomError(f"no metrics.csv in {run_dir}: is it a run folder?")
        try:
            config = load_saved_config(TrainConfig(), run_dir / "config.yaml")
        except VomError as err:
            raise VomError(f"config.yaml in {run_dir}: {err}") from None
        configs.append(config)
        series = metric_series(run_dir / "metrics.csv", "eval/return_mean")
        if not series[0]:
            raise VomError(f"metrics.csv in {run_dir} holds no evaluation yet (eval/return_mean)")
        curves[f"{config.variant} ({run_dir})"] = [series]
    references = reference_returns(configs[0]) if configs else {}
    path = plot_return_curves(curves, references, args.out, title=f"{configs[0].task} on {configs[0].backend}")
    print(f"wrote {path}")
    for name, [(frames, values)] in curves.items():
        line = f"{name}: final greedy return {values[-1]:.3f} at {frames[-1]} frames"
        if len(references) == 2:
            low, high = references.values()
            line += f", closes {(values[-1] - low) / (high - low):.0%} of the {' -> '.join(references)} gap"
        print(line)


def _cmd_make_scripted_pools(args: argparse.Namespace) -> None:
    from vom_torchrl.opponents.pool import SHIPPED_POOLS, write_scripted_pools

    for path in write_scripted_pools(args.directory or SHIPPED_POOLS):
        print(f"wrote {path}")


def _cmd_pools(args: argparse.Namespace) -> None:
    from vom_torchrl.opponents.pool import SHIPPED_POOLS, OpponentPool
    from vom_torchrl.tasks import get_task

    for manifest in sorted(SHIPPED_POOLS.glob("*/*.json")):
        pool = OpponentPool.load(manifest, get_task(manifest.parent.name))
        print(f"{pool.task.name}/{pool.name}: {len(pool)} members, kind {pool.kind}, made by `{pool.command}`")
        for member in pool.members:
            print(f"  {member['id']}: {member['description']}")


def _cmd_results_collect(args: argparse.Namespace) -> None:
    from pathlib import Path

    from vom_torchrl.results.collect import collect_results
    from vom_torchrl.results.cross_play import collect_cross_play, is_cross_play

    # a vom cross-play folder, or a vom run one
    collect = collect_cross_play if is_cross_play(Path(args.run_folder)) else collect_results
    written = collect(Path(args.run_folder), Path(args.dest))
    print(f"wrote {len(written)} files under {args.dest}")


def _cmd_results_table(args: argparse.Namespace) -> None:
    from vom_torchrl.results.tables import render_arguments

    print(render_arguments(args), end="")


def _cmd_results_figure(args: argparse.Namespace) -> None:
    from vom_torchrl.results.figures import figure_arguments

    print(f"wrote {figure_arguments(args)}")


def _cmd_results_update_docs(args: argparse.Namespace) -> None:
    from pathlib import Path

    from vom_torchrl.results.doc_blocks import update_blocks

    for name in args.files:
        print(f"{name}: {update_blocks(Path(name))} generated blocks rewritten")


def _add_results(sub: argparse._SubParsersAction) -> None:
    from vom_torchrl.results.arguments import add_figure_arguments, add_table_arguments

    results = sub.add_parser("results",
                             help="committed results: collect a run folder, print its tables, update the docs")
    actions = results.add_subparsers(dest="results_command", required=True)
    collect = actions.add_parser("collect", help="copy a finished vom run folder's small outputs (results/RECIPE/TASK)")
    collect.add_argument("run_folder", help="a finished vom run folder, e.g. runs/thesis/spread")
    collect.add_argument("dest", help="the results folder, e.g. results/thesis/spread")
    collect.set_defaults(run=_cmd_results_collect)
    table = actions.add_parser("table", help="the tables of a results folder (one task, or a recipe's task folders)")
    add_table_arguments(table)
    table.set_defaults(run=_cmd_results_table)
    figure = actions.add_parser("figure", help="one task's returns against the pools it played after training (PNG)")
    add_figure_arguments(figure)
    figure.set_defaults(run=_cmd_results_figure)
    update = actions.add_parser("update-docs", help="rewrite the generated tables of markdown files from their results")
    update.add_argument("files", nargs="+", help="e.g. README.md docs/replication.md")
    update.set_defaults(run=_cmd_results_update_docs)


class _SeedsThenOverrides(argparse.Action):
    """``--seeds 0 1 2 total_frames=500000``: the ``key=value`` tokens that an option's ``nargs='+'``
    would swallow are overrides, as they are after every other option; the rest must be integers."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: object,
                 option_string: str | None = None) -> None:
        tokens = [str(v) for v in values] if isinstance(values, list) else [str(values)]
        overrides = [t for t in tokens if "=" in t]
        seeds = [t for t in tokens if "=" not in t]
        bad = [t for t in seeds if not t.lstrip("-").isdigit()]
        if bad or not seeds:
            parser.error(f"argument {option_string}: seeds are integers, got {' '.join(bad) or 'none'}")
        namespace.seeds = [int(t) for t in seeds]
        namespace.overrides = [*(getattr(namespace, "overrides", None) or []), *overrides]


def _command(sub: argparse._SubParsersAction, name: str, help: str, run: Callable[[argparse.Namespace], int | None],
             positional: tuple[str, str, dict] | None = None, config: str | None = None,
             overrides: str | None = None) -> argparse.ArgumentParser:
    """A subcommand of the common shape: a positional argument, a ``--config`` recipe and
    ``key=value`` overrides, each where it has one."""
    parser = sub.add_parser(name, help=help)
    if positional is not None:
        arg, arg_help, options = positional
        parser.add_argument(arg, help=arg_help, **options)
    if config is not None:
        parser.add_argument("--config", help=config)
    if overrides is not None:
        parser.add_argument("overrides", nargs="*", help=f"key=value overrides, {overrides}")
    parser.set_defaults(run=run)
    return parser


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vom", description="Variational opponent modelling on TorchRL")
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("tasks", help="print the task registry").set_defaults(run=_cmd_tasks)
    _command(sub, "tour", "random learner vs every pool member, every task and backend", _cmd_tour,
             config="a recipe YAML (e.g. recipes/tour.yaml)", overrides="e.g. episodes_per_opponent=2")
    train = _command(sub, "train", "train a learner against a pool (recipes/nom.yaml, recipes/oracle_id.yaml)",
                     _cmd_train, config="a training recipe YAML", overrides="e.g. task=spread backend=mpe2")
    train.add_argument("--resume", action="store_true", help="continue the run in run_dir from its last checkpoint")
    _command(sub, "run", "the main job: dataset, opponent models, every variant, evaluation, report", _cmd_run,
             positional=("task", "a task from `vom tasks`", {"nargs": "?", "default": "speaker_listener"}),
             config="a pipeline recipe over the embedded quick default (recipes/run_*.yaml)",
             overrides="e.g. seeds=[0,1] train.total_frames=60000")
    _command(sub, "eval", "play a trained run against a pool, its own or another (eval.json)", _cmd_eval,
             positional=("run_dir", "a vom train run folder, or a vom run arm folder (RUN/arms/ARM-sSEED)", {}),
             overrides="e.g. pool=scripted:0,2 episodes=50 switch_prob=0.1")
    _command(sub, "cross-play", "a best response per pool member, played against every member", _cmd_cross_play,
             positional=("task", "a task from `vom tasks`", {}),
             config="a recipe over the embedded default (recipes/cross_play.yaml)",
             overrides="e.g. pool=thesis seeds=[0,1,2]")
    _command(sub, "select-pool", "from a cross-played pool, the members that most need different responses",
             _cmd_select_pool, positional=("cross_play", "a vom cross-play folder (runs/cross_play/TASK-POOL)", {}),
             overrides="e.g. size=5 min_gap_share=0.2 name=diverse")
    _command(sub, "sweep", "a grid or Optuna sweep of vom run over pipeline keys (recipes/sweep_*.yaml)", _cmd_sweep,
             positional=("sweep", "a sweep file, e.g. recipes/sweep_quick.yaml", {}),
             overrides="of the sweep file, e.g. out=runs/s1")
    pretrain = _command(sub, "pretrain-pool", "train a MADDPG opponent pool (one team per seed)", _cmd_pretrain_pool,
                        positional=("task", "double_speaker_listener, predator_prey or spread", {}),
                        config="a recipe over the embedded default (recipes/maddpg_pool.yaml)",
                        overrides="e.g. total_frames=500000")
    pretrain.add_argument("--seeds", nargs="+", default=[0, 1, 2, 3, 4], action=_SeedsThenOverrides,
                          help="one team per seed; key=value overrides may follow them")
    pretrain.add_argument("--runs", default="runs/pools", help="where the per-seed runs go (resumed if present)")
    pretrain.add_argument("--pool-dir", default=None, help="write the accepted pool here (default: the package)")
    pretrain.add_argument("--name", default=None,
                          help="the pool file's name (default maddpg; e.g. unseen for teams kept out of training)")
    pretrain.add_argument("--extend", default=None, metavar="POOL",
                          help="a shipped pretrained pool of the task whose teams come first, unchanged "
                               "(e.g. --name many --extend maddpg: the thesis's five teams and one per seed)")
    plot = sub.add_parser("plot", help="return curves of training runs as a PNG, beside reference policies")
    plot.add_argument("runs", nargs="+", help="run folders (each with metrics.csv and config.yaml)")
    plot.add_argument("--out", default="curves.png")
    plot.set_defaults(run=_cmd_plot)
    sub.add_parser("pools", help="list the shipped opponent pools").set_defaults(run=_cmd_pools)
    report = sub.add_parser("pool-report", help="competence and member agreement of every shipped pool (docs/pools.md)")
    report.add_argument("--out", help="write the markdown here (e.g. docs/pools.md) instead of printing it")
    report.add_argument("--episodes", type=int, default=200, help="episodes per member for the team returns")
    report.set_defaults(run=_cmd_pool_report)
    _add_results(sub)
    make = sub.add_parser("make-scripted-pools", help="regenerate the shipped scripted pools")
    make.add_argument("--directory", help="write here instead of the package's pools folder")
    make.set_defaults(run=_cmd_make_scripted_pools)
    return parser


def main(argv: list[str] | None = None) -> int:
    logging.getLogger("torchrl").setLevel(logging.WARNING)  # keep the progress bars readable
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    # key=value overrides may follow options too: `vom run spread --config r.yaml seeds=[0]`
    if extra and hasattr(args, "overrides") and all("=" in e and not e.startswith("-") for e in extra):
        args.overrides = [*args.overrides, *extra]
    elif extra:
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        return args.run(args) or 0
    except VomError as err:
        print(f"vom: error: {bounded(str(err))}", file=sys.stderr)
        return 2
    except OSError as err:  # the file system's refusal, with the path it refused
        where = f"{err.filename}: " if err.filename else ""
        print(f"vom: error: {bounded(f'{where}{err.strerror or err}')}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("vom: interrupted; the last checkpoints are kept: run the same command again to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
