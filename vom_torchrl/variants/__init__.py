"""The variants, one file each, and their registry: what each variant conditions the actor and critics on, and what the
pipeline needs to know of it.

A variant is a wiring, not a new algorithm: every variant trains with the same policy learner; it
only decides the context ``z`` that joins the observation. A variant is one class: subclass
:class:`Variant`, say which embedding network it needs, what a run costs, whether its agent
identifies opponents and which settings it reads, write :meth:`Variant.context`, and register it
with :func:`register_variant`; ``variant: NAME`` then selects it in a recipe, and its settings
live under ``variant_settings: {NAME: {...}}``.

``base`` holds :class:`Variant` and the registry; every other file here is one variant (``tom``,
``inference``, ...) or what several share (``embedding``, ``local_encoder``, ``local_inputs``).
"""

# every shipped variant registers as its file is imported
from vom_torchrl.variants import (  # noqa: E402,F401
    grover,
    inference,
    liam,
    nom,
    one_step,
    oracle_id,
    random_policy,
    tom,
    tom_attention,
)
from vom_torchrl.training.context import Context
from vom_torchrl.variants.base import VARIANTS, Variant, get_variant, register_variant

__all__ = ["VARIANTS", "Context", "Variant", "get_variant", "register_variant"]
