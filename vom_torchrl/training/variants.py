"""The variant registry: what each variant conditions the actor and critics on, and what the
pipeline needs to know of it.

A variant is a wiring, not a new algorithm: every variant trains with the same policy learner; it
only decides the context ``z`` that joins the observation. A variant is one class: subclass
:class:`Variant`, say which embedding network it needs, what a run costs, whether its agent
identifies opponents and which settings it reads, write :meth:`Variant.context`, and register it
with :func:`register_variant`; ``variant: NAME`` then selects it in a recipe, and its settings
live under ``variant_settings: {NAME: {...}}``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

import torch
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torchrl.envs.transforms import Transform

from vom_torchrl.config import COUNT, NON_NEGATIVE, POSITIVE, Interval, check_values
from vom_torchrl.errors import VomError, first_line
from vom_torchrl.keys import OBSERVATION, PREV_ACTION, PREV_REWARD
from vom_torchrl.modules.context import CONTEXT, EmbeddingContext, OpponentIdOneHot
from vom_torchrl.modules.opponent_model import encoder_sizes
from vom_torchrl.objectives.inference_kl import InferenceContext
from vom_torchrl.objectives.recomputed_context import RecomputedContext
from vom_torchrl.objectives.soft_update import ForeachSoftUpdate
from vom_torchrl.opponents.pool import OpponentPool
from vom_torchrl.registry import Registry
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.training.learner import Learner, OptimiserGroup

#: the inference network's warm-start episodes coincide with no training or evaluation episode
WARM_START_SEED_OFFSET = 2_000_003


@dataclass(frozen=True)
class Context:
    """What a variant feeds to actor and critics besides the observation.

    ``module`` computes the context from the tensordict, under ``keys``, ``dim`` wide;
    ``env_transforms`` builds what the variant's envs must add (one fresh set per env), e.g. the
    opponent embedding computed as the episode unfolds.
    """

    module: TensorDictModule | None = None
    keys: tuple[NestedKey, ...] = ()
    dim: int = 0
    env_transforms: Callable[[], list[Transform]] = list
    actor_module: TensorDictModule | None = None  # the actor update's context, if not ``module``'s
    critic_module: TensorDictModule | None = None  # the critics' context, if not ``module``'s
    # trained beside the policy, given the policy's learner (one may sample its replay)
    auxiliaries: Callable[[Learner], list[Learner]] = lambda policy: []
    # recomputes the critics' context on sampled whole episodes before each policy update; the
    # policy learner then samples episodes instead of transitions (the thesis's psi and psi')
    relabel: RecomputedContext | None = None
    # what the policy's replay keeps besides its loss's inputs: the data of an auxiliary sampling it
    replay_keys: tuple[NestedKey, ...] = ()
    # optimiser groups the policy learner steps besides actor and critics: a context network that
    # the policy's losses train through the relabelled context (an encoder trained end to end)
    policy_groups: Callable[[], list[OptimiserGroup]] = list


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


@register_variant
class NoModel(Variant):
    """NOM: the learner's observation only."""

    name = "nom"


@register_variant
class RandomPolicy(Variant):
    """Random: uniform actions, nothing trained; the floor of every return figure (figure 5.4)."""

    name = "random"
    relative_cost = 0.0
    learns = False


@register_variant
class OracleId(Variant):
    """The one-hot id of the playing opponent: an upper bound that no opponent model can pass."""

    name = "oracle_id"

    def context(self, pool: OpponentPool, config: TrainConfig) -> Context:
        return Context(OpponentIdOneHot(len(pool)), (CONTEXT,), len(pool))


def _load_model(pool: OpponentPool, config: TrainConfig, kind: str):
    from vom_torchrl.training.opponent_model import load_opponent_model

    if config.opponent_model is None:
        raise VomError(f"variant {config.variant!r} needs a trained opponent model: set opponent_model=PATH")
    encoder, manifest = load_opponent_model(config.opponent_model, config.task, pool.name)
    if manifest["pool_size"] != len(pool):
        raise VomError(f"opponent model {config.opponent_model} was trained against {manifest['pool_size']} opponents; "
                       f"pool {pool.name!r} has {len(pool)}")
    if manifest["kind"] != kind:
        raise VomError(f"variant {config.variant!r} needs a {kind!r} opponent model, "
                       f"{config.opponent_model} is {manifest['kind']!r}")
    return encoder


class _Embedding(Variant):
    """Actor and critics read the embedding network's ``z`` of the playing opponent's trajectory so
    far, computed in the env at every step."""

    relative_cost = 1.6

    def context(self, pool: OpponentPool, config: TrainConfig) -> Context:
        from vom_torchrl.envs.opponent_embedding import OpponentEmbedding

        encoder = _load_model(pool, config, self.model_kind)
        return Context(EmbeddingContext(), (CONTEXT,), encoder_sizes(encoder)[0],
                       env_transforms=lambda: [OpponentEmbedding(encoder)])


@register_variant
class TrueOpponentModel(_Embedding):
    """TOM: the VAE embedding of the playing opponent's trajectory so far (thesis 5.3.2)."""

    name = "tom"
    model_kind = "vae"


@register_variant
class Grover(_Embedding):
    """Grover et al. 2018: the point embedding trained by imitation and the triplet loss."""

    name = "grover"
    model_kind = "grover"


#: what the inference variant's actor update and critics may read: the embedding network's sample of
#: the opponent's trajectory (training only, as the VAE's dataset is) or the inference sample
CONTEXT_INPUTS = {"embedding": ("embedding", "z"), "inference": ("inference", "z")}

#: what the inference network may read: the learner's own data only (thesis 4.4)
INFERENCE_INPUTS = {
    "observation": OBSERVATION,
    "action": PREV_ACTION,
    "reward": PREV_REWARD,
}


ContextInput = Literal["embedding", "inference"]


def check_local_inputs(inputs: list[str], network: str) -> None:
    """Refuse inputs of a network that acts at execution other than the learner's own data."""
    bad = [name for name in inputs if name not in INFERENCE_INPUTS]
    if bad or not inputs:
        raise VomError(f"inputs may hold only {', '.join(INFERENCE_INPUTS)} ({network} acts without opponent "
                       f"data); got {list(inputs)}")


@dataclass
class InferenceSettings:
    """The inference variant's own settings (``variant_settings.inference``); thesis table 5.2's
    values are the defaults."""

    inputs: list[str] = field(default_factory=lambda: ["observation", "action", "reward"])  # figure 5.5's ablation
    actor_input: ContextInput = "embedding"  # what the actor update reads (thesis 4.5: the embedding)
    # what the critics read (thesis algorithm 2: the inference sample). ``embedding`` trains actor and
    # critics exactly as TOM does; the critics exist only in training, so they may read opponent data
    critic_input: ContextInput = "inference"
    depth: int = 4  # layers, the LSTM and the (loc, scale) head included
    width: int = 200
    # the critics' context: z ~ q_psi recomputed on sampled episodes, z' ~ q_psi' at the next step
    # (thesis algorithm 2); false: the context the env computed at collection, stored in the replay
    target_network: bool = True
    lr: float = 1e-4
    grad_clip: float = 0.2
    batch_episodes: int | None = None  # whole episodes per inference update; None: batch_size // T
    update_every: int = 1  # one inference update per this many policy updates (thesis: every one)
    warm_start_episodes: int = 0  # random-learner episodes the inference replay starts with
    warm_start_updates: int = 0  # inference updates on them before the first frame

    limits: ClassVar[dict[str, Interval]] = {
        "depth": Interval(3),  # input layer, LSTM and head
        **dict.fromkeys(("width", "batch_episodes", "update_every"), COUNT),
        **dict.fromkeys(("warm_start_episodes", "warm_start_updates"), NON_NEGATIVE),
        **dict.fromkeys(("lr", "grad_clip"), POSITIVE),
    }

    def check(self) -> None:
        check_local_inputs(self.inputs, "the inference network")


@register_variant
class Inference(Variant):
    """Acts on samples of ``q(z | o, a_{t-1}, r_{t-1})``; the actor update reads the embedding.

    The inference network trains beside the policy on whole episodes with ``KL(q || p)`` (eq. 4.11)
    to the frozen VAE embedding ``p``; at execution it replaces the embedding, so the policy needs
    no opponent data. ``inputs`` chooses its inputs (the ablation of figure 5.5).

    With ``warm_start_episodes`` the inference replay starts with that many episodes of a uniformly
    random learner (opponent data used in training only, as the VAE's dataset is), and the network
    trains ``warm_start_updates`` times on them before the first frame.
    """

    name = "inference"
    model_kind = "vae"
    relative_cost = 4.0
    identifies = True
    settings_class = InferenceSettings
    settings: InferenceSettings

    def check(self, config: TrainConfig) -> None:
        if self.settings.critic_input == "embedding" and self.settings.target_network:
            raise VomError("variant_settings.inference.critic_input=embedding: the critics read the stored embedding, "
                           "and target_network (psi') recomputes an inference context they would not read; "
                           "set target_network=false")
        if self.settings.warm_start_episodes % config.num_envs:
            raise VomError(f"variant_settings.inference.warm_start_episodes ({self.settings.warm_start_episodes}) must "
                           f"be a multiple of num_envs ({config.num_envs})")
        if self.settings.warm_start_updates and not self.settings.warm_start_episodes:
            raise VomError("variant_settings.inference.warm_start_updates needs warm_start_episodes to train on")

    def report_note(self) -> str:
        if not self.settings.warm_start_episodes:
            return ""
        return (f"the inference network starts from {self.settings.warm_start_episodes} random-learner episodes "
                f"against the pool, trained on {self.settings.warm_start_updates} times before the first frame "
                "(opponent data in training only)")

    def context(self, pool: OpponentPool, config: TrainConfig) -> Context:
        from vom_torchrl.data.random_episodes import random_learner_episodes
        from vom_torchrl.data.replay import make_episode_replay
        from vom_torchrl.envs.opponent_embedding import OpponentEmbedding
        from vom_torchrl.envs.previous_step import PreviousActionReward
        from vom_torchrl.modules.opponent_model import make_recurrent_encoder
        from vom_torchrl.objectives.inference_kl import InferenceKLLoss
        from vom_torchrl.tasks import get_task

        settings = self.settings
        spec = get_task(config.task)
        encoder = _load_model(pool, config, self.model_kind)
        z_dim = encoder_sizes(encoder)[0]
        widths = {"observation": spec.learner_obs_dim, "action": spec.learner_action_dim, "reward": 1}
        network = make_recurrent_encoder([INFERENCE_INPUTS[n] for n in settings.inputs],
                                         sum(widths[n] for n in settings.inputs), z_dim, settings.width,
                                         prefix="inference", depth=settings.depth)
        # the targets: the embedding the env computed, stored in the replay; psi' when the critics
        # read a recomputed context
        loss = InferenceKLLoss(network, delay_inference=settings.target_network)

        def data_transforms() -> list[Transform]:
            return [PreviousActionReward(spec.learner_action_dim), OpponentEmbedding(encoder)]

        def warm_start_data():
            torch.manual_seed(config.seed + WARM_START_SEED_OFFSET)  # the random learner and the warm-start updates
            return random_learner_episodes(config.task, config.backend, pool, settings.warm_start_episodes,
                                           config.num_envs, data_transforms, seed=config.seed + WARM_START_SEED_OFFSET,
                                           device=config.device)

        def auxiliaries(policy: Learner) -> list[Learner]:
            warm_frames = settings.warm_start_episodes * spec.episode_length
            replay = make_episode_replay(warm_frames + config.replay_capacity
                                         - config.replay_capacity % config.num_envs,
                                         config.num_envs, spec.episode_length,
                                         settings.batch_episodes or max(1, config.batch_size // spec.episode_length),
                                         config.device)

            def ready(frames: int) -> bool:  # every sub-environment has stored at least one whole sequence
                return len(replay) >= max(replay.num_envs * replay.seq_len, replay.num_sequences * replay.seq_len)

            group = OptimiserGroup("inference", ("loss_inference",), list(network.parameters()), settings.lr,
                                   settings.grad_clip)
            target = ForeachSoftUpdate(loss, tau=config.tau) if settings.target_network else None
            return [Learner("inference", loss, [group], replay, ready, target_updater=target, monitor=_collected_kl,
                            keys=[*loss.in_keys, "is_init"], warm_start_data=warm_start_data if warm_frames else None,
                            warm_start_updates=settings.warm_start_updates, every=settings.update_every)]

        return Context(
            EmbeddingContext(in_key=("inference", "z")), (CONTEXT,), z_dim,
            env_transforms=lambda: [*data_transforms(), OpponentEmbedding(network, prefix="inference")],
            actor_module=EmbeddingContext(in_key=CONTEXT_INPUTS[settings.actor_input]),
            critic_module=EmbeddingContext(in_key=CONTEXT_INPUTS[settings.critic_input]),
            auxiliaries=auxiliaries,
            relabel=InferenceContext(loss) if settings.target_network else None,
        )


def _collected_kl(batch) -> dict[str, float]:
    """KL(q || p) on the episodes just collected, from the distributions the env computed with the
    current networks: the inference network's error on data it has not trained on. Far above the
    training KL, it says the network memorises its replay instead of inferring the opponent."""
    from vom_torchrl.objectives.inference_kl import gaussian_kl

    kl = gaussian_kl(batch["inference", "loc"], batch["inference", "scale"],
                     batch["embedding", "loc"], batch["embedding", "scale"])
    return {"kl_collected": kl.mean().item()}


def get_variant(config: TrainConfig) -> Variant:
    """``config.variant`` with its settings, resolved once per run; settings of an unknown variant
    are refused (a typo would otherwise be silently ignored)."""
    unknown = [name for name in config.variant_settings if name not in VARIANTS]
    if unknown:
        raise VomError(f"variant_settings for unknown variants {', '.join(map(repr, unknown))}; "
                       f"known variants: {', '.join(VARIANTS)}")
    return VARIANTS.lookup(config.variant).from_config(config)


# the variants of their own files register as they are imported (after the registry exists)
from vom_torchrl.training import local_encoder  # noqa: E402,F401
