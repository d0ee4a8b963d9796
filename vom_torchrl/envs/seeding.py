"""Seeds of any size for simulators that take 32 bits.

A config's seed may be any integer in [0, 2**63) (``config.SEED``), and the project derives more
from it (a training segment's, the evaluation's). VMAS seeds numpy's legacy generator, which takes
at most 2**32 - 1. A seed that fits is passed as it is, so every run made with one keeps its
numbers; a larger one is hashed into 32 bits by numpy's ``SeedSequence``.
"""

from __future__ import annotations

import numpy as np

#: one past the largest seed numpy's legacy generator takes
LEGACY_LIMIT = 2**32


def fit_seed(*entropy: int) -> int:
    """A seed below 2**32 from ``entropy``: the one integer itself where it fits, else its hash."""
    if len(entropy) == 1 and 0 <= entropy[0] < LEGACY_LIMIT:
        return entropy[0]
    return int(np.random.SeedSequence(list(entropy)).generate_state(1)[0])


def segment_seed(seed: int, segment: int) -> int:
    """The seed of a training segment (the stretch between two checkpoints): ``seed * 100003 +
    segment`` where that fits in 32 bits, as every run so far was made, else a hash of both."""
    derived = seed * 100_003 + segment
    return derived if derived < LEGACY_LIMIT else fit_seed(seed, segment)
