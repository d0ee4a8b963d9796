"""A variant registered in the user's own module runs through `vom run`, workers included."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import pytest

from tests.pipeline.conftest import tiny_pipeline
from vom_torchrl.errors import VomError
from vom_torchrl.pipeline.run import run_pipeline
from vom_torchrl.variants import VARIANTS

#: integration checks: a user's variant through `vom run`; `pytest -m "not slow"` leaves them out
pytestmark = pytest.mark.slow

MODULE = textwrap.dedent('''
    """A lab's own variant: the opponent id, scaled, as the context (a stand-in for a new model)."""
    from vom_torchrl.modules.context import CONTEXT, OpponentIdOneHot
    from vom_torchrl.training.context import Context
    from vom_torchrl.variants import Variant, register_variant


    @register_variant
    class LabOracle(Variant):
        name = "lab_oracle"
        relative_cost = 0.5

        def context(self, pool, config):
            return Context(OpponentIdOneHot(len(pool)), (CONTEXT,), len(pool))
''')


def test_a_user_module_variant_runs_through_vom_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "lab_variants.py").write_text(MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))  # spawned workers inherit sys.path
    try:
        config = tiny_pipeline(tmp_path / "run", arms=["lab"], seeds=[0], jobs=1, imports=["lab_variants"],
                               define_arms={"lab": {"variant": "lab_oracle"}})
        report = run_pipeline(config)
        results = json.loads((report.parent / "results.json").read_text())
        assert "lab" in results["returns"] and (tmp_path / "run" / "arms" / "lab-s0" / "result.json").is_file()
    finally:
        VARIANTS.pop("lab_oracle", None)


def test_an_import_that_fails_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(VomError, match="imports: cannot import 'no_such_lab_module'"):
        run_pipeline(tiny_pipeline(tmp_path / "run", imports=["no_such_lab_module"]))


def test_a_duplicate_variant_name_is_refused() -> None:
    from vom_torchrl.variants import Variant, register_variant

    class Tom(Variant):
        name = "tom"

    with pytest.raises(VomError, match="a variant named 'tom' is registered already"):
        register_variant(Tom)
