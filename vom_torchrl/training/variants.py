"""The variant registry: what each variant conditions the actor and critics on.

A variant is a wiring, not a new algorithm: every variant trains with :class:`GumbelTD3Loss`; it
only decides the context ``z`` that joins the observation. Register a new one with
:func:`register_variant` and select it in a recipe with ``variant: NAME``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torchrl.envs.transforms import Transform
from torchrl.objectives import SoftUpdate

from vom_torchrl.errors import VomError
from vom_torchrl.keys import OBSERVATION, PREV_ACTION, PREV_REWARD
from vom_torchrl.modules.context import CONTEXT, EmbeddingContext, OpponentIdOneHot
from vom_torchrl.objectives.inference_kl import InferenceContext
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
    auxiliaries: Callable[[], list[Learner]] = list  # trained beside the policy, one replay each
    # recomputes the critics' context on sampled whole episodes before each policy update; the
    # policy learner then samples episodes instead of transitions (the thesis's psi and psi')
    relabel: InferenceContext | None = None
    learns: bool = True  # False: the variant plays uniformly at random and nothing trains


ContextFactory = Callable[[OpponentPool, TrainConfig], Context]
VARIANTS: Registry[ContextFactory] = Registry("variant")


def register_variant(name: str) -> Callable[[ContextFactory], ContextFactory]:
    """Add a variant under ``name``; a second registration of a name is refused, not overwritten."""
    return VARIANTS.register(name)


@register_variant("nom")
def no_model(pool: OpponentPool, config: TrainConfig) -> Context:
    """NOM: the learner's observation only."""
    return Context()


@register_variant("random")
def random_policy(pool: OpponentPool, config: TrainConfig) -> Context:
    """Random: uniform actions, nothing trained; the floor of every return figure (figure 5.4)."""
    return Context(learns=False)


@register_variant("oracle_id")
def oracle_id(pool: OpponentPool, config: TrainConfig) -> Context:
    """The one-hot id of the playing opponent: an upper bound that no opponent model can pass."""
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
        raise VomError(f"variant {config.variant!r} needs a {kind!r} opponent model, {config.opponent_model} is {manifest['kind']!r}")
    return encoder, manifest["z_dim"], manifest["width"]


def _embedding(pool: OpponentPool, config: TrainConfig, kind: str) -> Context:
    from vom_torchrl.envs.opponent_embedding import OpponentEmbedding

    encoder, z_dim, width = _load_model(pool, config, kind)
    return Context(
        EmbeddingContext(), (CONTEXT,), z_dim,
        env_transforms=lambda: [OpponentEmbedding(encoder, z_dim, width)],
    )


@register_variant("tom")
def true_opponent_model(pool: OpponentPool, config: TrainConfig) -> Context:
    """TOM: the VAE embedding of the playing opponent's trajectory so far (thesis 5.3.2)."""
    return _embedding(pool, config, "vae")


@register_variant("grover")
def grover(pool: OpponentPool, config: TrainConfig) -> Context:
    """Grover et al. 2018: the point embedding trained by imitation and the triplet loss."""
    return _embedding(pool, config, "grover")


#: what the inference variant's actor update reads: the embedding (thesis 4.5) or the inference sample
ACTOR_INPUTS = {"embedding": ("embedding", "z"), "inference": ("inference", "z")}

#: what the inference network may read: the learner's own data only (thesis 4.4)
INFERENCE_INPUTS = {
    "observation": OBSERVATION,
    "action": PREV_ACTION,
    "reward": PREV_REWARD,
}


@register_variant("inference")
def inference(pool: OpponentPool, config: TrainConfig) -> Context:
    """Acts on samples of ``q(z | o, a_{t-1}, r_{t-1})``; the actor update reads the embedding.

    The inference network trains beside TD3 on whole episodes with ``KL(q || p)`` (eq. 4.11) to the
    frozen VAE embedding ``p``; at execution it replaces the embedding, so the policy needs no
    opponent data. ``inference_inputs`` chooses its inputs (the ablation of figure 5.5).

    With ``inference_warm_start_episodes`` the inference replay starts with that many episodes of a
    uniformly random learner (opponent data used in training only, as the VAE's dataset is), and
    the network trains ``inference_warm_start_updates`` times on them before the first frame.
    """
    from vom_torchrl.data.random_episodes import random_learner_episodes
    from vom_torchrl.data.replay import make_episode_replay
    from vom_torchrl.envs.opponent_embedding import OpponentEmbedding
    from vom_torchrl.envs.previous_step import PreviousActionReward
    from vom_torchrl.modules.opponent_model import make_recurrent_encoder
    from vom_torchrl.objectives.inference_kl import InferenceKLLoss
    from vom_torchrl.tasks import get_task

    check_variant_keys(config)
    spec = get_task(config.task)
    encoder, z_dim, width = _load_model(pool, config, "vae")
    widths = {"observation": spec.learner_obs_dim, "action": spec.learner_action_dim, "reward": 1}
    network = make_recurrent_encoder([INFERENCE_INPUTS[n] for n in config.inference_inputs],
                                     sum(widths[n] for n in config.inference_inputs), z_dim, config.inference_width,
                                     prefix="inference", depth=config.inference_depth)
    # the targets: the embedding the env computed, stored in the replay; psi' when the critics
    # read a recomputed context
    loss = InferenceKLLoss(network, delay_inference=config.inference_target_network)

    def data_transforms() -> list[Transform]:
        return [PreviousActionReward(spec.learner_action_dim), OpponentEmbedding(encoder, z_dim, width)]

    def warm_start_data():
        torch.manual_seed(config.seed + WARM_START_SEED_OFFSET)  # the random learner and the warm-start updates
        return random_learner_episodes(config.task, config.backend, pool, config.inference_warm_start_episodes,
                                       config.num_envs, data_transforms, seed=config.seed + WARM_START_SEED_OFFSET)

    def auxiliaries() -> list[Learner]:
        warm_frames = config.inference_warm_start_episodes * spec.episode_length
        replay = make_episode_replay(warm_frames + config.replay_capacity - config.replay_capacity % config.num_envs,
                                     config.num_envs, spec.episode_length,
                                     config.inference_batch_episodes or max(1, config.batch_size // spec.episode_length))

        def ready(frames: int) -> bool:  # every sub-environment has stored at least one whole sequence
            return len(replay) >= max(replay.num_envs * replay.seq_len, replay.num_sequences * replay.seq_len)

        group = OptimiserGroup("inference", ("loss_inference",), list(network.parameters()), config.lr_inference,
                               config.grad_clip_inference)
        target = SoftUpdate(loss, tau=config.tau) if config.inference_target_network else None
        return [Learner("inference", loss, [group], replay, ready, target_updater=target, monitor=_collected_kl,
                        keys=[*loss.in_keys, "is_init"], warm_start_data=warm_start_data if warm_frames else None,
                        warm_start_updates=config.inference_warm_start_updates)]

    return Context(
        EmbeddingContext(in_key=("inference", "z")), (CONTEXT,), z_dim,
        env_transforms=lambda: [*data_transforms(), OpponentEmbedding(network, z_dim, config.inference_width,
                                                                      prefix="inference")],
        actor_module=EmbeddingContext(in_key=ACTOR_INPUTS[config.inference_actor_input]),
        auxiliaries=auxiliaries,
        relabel=InferenceContext(loss) if config.inference_target_network else None,
    )


def _collected_kl(batch) -> dict[str, float]:
    """KL(q || p) on the episodes just collected, from the distributions the env computed with the
    current networks: the inference network's error on data it has not trained on. Far above the
    training KL, it says the network memorises its replay instead of inferring the opponent."""
    from vom_torchrl.objectives.inference_kl import gaussian_kl

    kl = gaussian_kl(batch["inference", "loc"], batch["inference", "scale"],
                     batch["embedding", "loc"], batch["embedding", "scale"])
    return {"kl_collected": kl.mean().item()}


def check_variant_keys(config: TrainConfig) -> None:
    """Refuse an unknown variant, or an inference network asked to read opponent data, before
    anything is built or loaded."""
    VARIANTS.lookup(config.variant)
    bad = [name for name in config.inference_inputs if name not in INFERENCE_INPUTS]
    if config.variant == "inference" and (bad or not config.inference_inputs):
        raise VomError(f"the inference network acts without opponent data: inference_inputs may hold only "
                       f"{', '.join(INFERENCE_INPUTS)}; got {list(config.inference_inputs)}")
    if config.inference_actor_input not in ACTOR_INPUTS:
        raise VomError(f"inference_actor_input must be one of {', '.join(ACTOR_INPUTS)}, got {config.inference_actor_input!r}")


def get_variant(name: str, pool: OpponentPool, config: TrainConfig) -> Context:
    check_variant_keys(replace(config, variant=name))
    return VARIANTS[name](pool, config)
