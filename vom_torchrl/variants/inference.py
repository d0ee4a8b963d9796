"""The thesis's inference agent (section 4.4, algorithm 2): an LSTM over the learner's own
``(o, a_{t-1}, r_{t-1})`` trained with KL to the frozen VAE embedding, which it replaces at execution."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Literal

import torch
from torchrl.envs.transforms import Transform

from vom_torchrl.config import COUNT, NON_NEGATIVE, POSITIVE, Interval
from vom_torchrl.errors import VomError
from vom_torchrl.modules.context import CONTEXT, EmbeddingContext
from vom_torchrl.modules.opponent_model import encoder_sizes
from vom_torchrl.objectives.inference_kl import InferenceContext
from vom_torchrl.objectives.soft_update import ForeachSoftUpdate
from vom_torchrl.opponents.pool import OpponentPool
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.training.context import Context
from vom_torchrl.training.learner import Learner, OptimiserGroup
from vom_torchrl.variants.base import Variant, register_variant
from vom_torchrl.variants.embedding import load_model
from vom_torchrl.variants.local_inputs import check_local_inputs

#: the inference network's warm-start episodes coincide with no training or evaluation episode
WARM_START_SEED_OFFSET = 2_000_003


#: what the inference variant's actor update and critics may read: the embedding network's sample of
#: the opponent's trajectory (training only, as the VAE's dataset is) or the inference sample
CONTEXT_INPUTS = {"embedding": ("embedding", "z"), "inference": ("inference", "z")}

ContextInput = Literal["embedding", "inference"]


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
        from vom_torchrl.modules.opponent_model import make_local_encoder
        from vom_torchrl.objectives.inference_kl import InferenceKLLoss

        settings = self.settings
        spec = pool.task
        encoder = load_model(pool, config, self.model_kind)
        z_dim = encoder_sizes(encoder)[0]
        network = make_local_encoder(spec, settings.inputs, z_dim, settings.width, prefix="inference",
                                     depth=settings.depth)
        # the targets: the embedding the env computed, stored in the replay; psi' when the critics
        # read a recomputed context
        loss = InferenceKLLoss(network, delay_inference=settings.target_network)

        def data_transforms() -> list[Transform]:
            return [PreviousActionReward(spec.learner_action_dim), OpponentEmbedding(encoder)]

        def warm_start_data():
            torch.manual_seed(config.seed + WARM_START_SEED_OFFSET)  # the random learner and the warm-start updates
            return random_learner_episodes(spec, config.backend, pool, settings.warm_start_episodes,
                                           config.num_envs, data_transforms, seed=config.seed + WARM_START_SEED_OFFSET,
                                           device=torch.device(config.device))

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
