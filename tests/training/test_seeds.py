"""Seeds of any size in [0, 2**63): a small seed keeps the numbers it always gave, a large one is
hashed into what the simulators take, and a run made with one is as repeatable as any other."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from vom_torchrl.envs.seeding import LEGACY_LIMIT, fit_seed, segment_seed
from vom_torchrl.train.run import train
from vom_torchrl.training.loop import RESULT


def test_a_seed_that_fits_is_kept_and_a_larger_one_hashed() -> None:
    assert fit_seed(0) == 0 and fit_seed(LEGACY_LIMIT - 1) == LEGACY_LIMIT - 1
    big = fit_seed(2**62)
    assert 0 <= big < LEGACY_LIMIT and big == fit_seed(2**62) and big != fit_seed(2**62 + 1)
    assert segment_seed(7, 3) == 7 * 100_003 + 3  # the derivation every run so far was made with
    assert segment_seed(42_949, 0) < LEGACY_LIMIT  # 42,949 * 100,003 passes 2**32: hashed
    assert segment_seed(42_949, 0) != segment_seed(42_949, 1)


@pytest.mark.slow
def test_a_run_with_a_seed_past_32_bits_trains_and_repeats(tiny, tmp_path: Path) -> None:
    results = []
    for name in ("a", "b"):
        run = tmp_path / name
        train(tiny(seed=2**62 + 5, backend="vmas", run_dir=str(run)))
        results.append(json.loads((run / RESULT).read_text())["final_eval"])
    assert results[0] == results[1]
