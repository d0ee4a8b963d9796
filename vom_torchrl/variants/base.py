"""The variant base class and its registry: what ``variant: NAME`` selects."""

from __future__ import annotations

from typing import Any, ClassVar

from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException
from tensordict.utils import NestedKey

from vom_torchrl.config import check_values
from vom_torchrl.errors import VomError, first_line
from vom_torchrl.opponents.pool import OpponentPool
from vom_torchrl.registry import Registry
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.training.context import Context


class Variant:
    """One variant: its context, and what the pipeline asks of it instead of testing its name.

    Class attributes (override them in a subclass):

    * ``name``: what ``variant:`` selects;
    * ``model_kind``: the embedding network its runs need (``vae``, ``grover``), trained by the
      pipeline and passed as ``opponent_model``; None for none;
    * ``relative_cost``: a run's wall clock beside NOM's, so the pipeline starts the longest first;
    * ``identifies``: its agent infers the opponent at execution (table 5.4 is measured for it);
    * ``identification_keys``: where table 5.4 reads the embedding network's and the inferred
      embeddings (the first None for a variant without an embedding network);
    * ``learns``: False for a variant that plays uniformly at random and trains nothing;
    * ``settings_class``: the dataclass of its own settings, read from ``variant_settings[name]``.

    An instance holds its settings, resolved once from the config (:meth:`from_config`).
    """

    name: ClassVar[str]
    model_kind: ClassVar[str | None] = None
    relative_cost: ClassVar[float] = 1.0
    identifies: ClassVar[bool] = False
    identification_keys: ClassVar[tuple[NestedKey | None, NestedKey]] = (("embedding", "loc"), ("inference", "loc"))
    learns: ClassVar[bool] = True
    settings_class: ClassVar[type | None] = None

    def __init__(self, settings: Any = None) -> None:
        self.settings = settings

    @classmethod
    def from_config(cls, config: TrainConfig) -> Variant:
        """The variant with its settings: ``config.variant_settings[name]`` over the settings
        class's defaults; a key the class does not have is refused in one line."""
        given = config.variant_settings.get(cls.name, {})
        if cls.settings_class is None:
            if given:
                raise VomError(f"variant {cls.name!r} takes no settings; "
                               f"got variant_settings.{cls.name}: {dict(given)}")
            return cls()
        try:
            merged = OmegaConf.merge(OmegaConf.structured(cls.settings_class), given)
            settings = OmegaConf.to_object(merged)
        except OmegaConfBaseException as err:
            raise VomError(f"variant_settings.{cls.name}: {first_line(err)}") from None
        check_values(settings, f"variant_settings.{cls.name}.")
        return cls(settings)

    def context(self, pool: OpponentPool, config: TrainConfig) -> Context:
        """What the policy reads besides the observation, built once per run."""
        return Context()

    def check(self, config: TrainConfig) -> None:
        """Refuse, in one line, settings that cannot run with ``config`` (before anything is built)."""

    def report_note(self) -> str:
        """A sentence for the pipeline's report on data the run used that its frames do not count."""
        return ""


VARIANTS: Registry[type[Variant]] = Registry("variant")


def register_variant(cls: type[Variant]) -> type[Variant]:
    """Add a :class:`Variant` subclass under its ``name``; a taken name is refused, not overwritten."""
    return VARIANTS.register(cls.name)(cls)


def get_variant(config: TrainConfig) -> Variant:
    """``config.variant`` with its settings, resolved once per run; settings of an unknown variant
    are refused (a typo would otherwise be silently ignored)."""
    unknown = [name for name in config.variant_settings if name not in VARIANTS]
    if unknown:
        raise VomError(f"variant_settings for unknown variants {', '.join(map(repr, unknown))}; "
                       f"known variants: {', '.join(VARIANTS)}")
    return VARIANTS.lookup(config.variant).from_config(config)
