"""``vom cross-play``: whether a pool can reward an opponent model at all (docs/pools.md)."""
