"""``vom results table``'s and ``figure``'s arguments, in a module of their own: the CLI builds its
parsers from them without importing the tables' dependencies, and a generated doc block's command
is read with the very same parser (:mod:`.doc_blocks`)."""

from __future__ import annotations

import argparse


def _add_source_arguments(parser: argparse.ArgumentParser, folder_help: str) -> None:
    """What both commands read: a results folder, more arms of its tasks, or a folder of holdout runs."""
    parser.add_argument("folder", help=folder_help)
    parser.add_argument("--with", dest="more", metavar="FOLDER", action="append", default=[],
                        help="more arms of the same tasks from another results folder (e.g. results/thesis_arms); "
                             "repeat it for several")
    parser.add_argument("--holdout", action="store_true",
                        help="FOLDER holds one results folder per member left out (vom run ... holdout=K): "
                             "leave one out")
    parser.add_argument("--pool-size", dest="pool_sizes", metavar="FOLDER", action="append", default=[],
                        help="the same task's arms trained and played against another pool (vom run ... pool=many): "
                             "each arm per pool; repeat it for several")


def add_table_arguments(parser: argparse.ArgumentParser) -> None:
    """``vom results table``'s arguments; a generated block's command is read with the same."""
    _add_source_arguments(parser, "e.g. results/thesis or results/thesis/spread")
    parser.add_argument("--summary", action="store_true", help="one row per task (the README's table)")
    parser.add_argument("--allow-mixed-commits", action="store_true",
                        help="table a task whose runs came from more than one commit (said under the table)")
    parser.add_argument("--ceiling", default="oracle_id", metavar="ARM",
                        help="the arm the gap's shares are measured to (default oracle_id; the quick default: tom)")


def add_figure_arguments(parser: argparse.ArgumentParser) -> None:
    """``vom results figure``'s arguments."""
    _add_source_arguments(parser, "one task's results folder, e.g. results/generalisation/speaker_listener")
    parser.add_argument("--out", required=True, help="the PNG to write, e.g. docs/figures/generalisation.png")
