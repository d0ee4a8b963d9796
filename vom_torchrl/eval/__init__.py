"""``vom eval``: a trained run played against opponents it may never have met."""
