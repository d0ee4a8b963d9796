"""``vom train``: the entry that resolves a run's names once and hands the objects to the loop."""
