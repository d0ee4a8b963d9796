"""What a network that acts at execution may read: the learner's own data, never the opponent's."""

from __future__ import annotations

from vom_torchrl.errors import VomError
from vom_torchrl.keys import LOCAL_INPUTS


def check_local_inputs(inputs: list[str], network: str) -> None:
    """Refuse inputs of a network that acts at execution other than the learner's own data."""
    bad = [name for name in inputs if name not in LOCAL_INPUTS]
    if bad or not inputs:
        raise VomError(f"inputs may hold only {', '.join(LOCAL_INPUTS)} ({network} acts without opponent "
                       f"data); got {list(inputs)}")
