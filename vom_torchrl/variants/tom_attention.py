"""TOM with attention: one VAE embedding per opponent agent, pooled by multi-head attention (issue 27,
after Iqbal and Sha 2019), for tasks with several opponents (predator-prey's three predators)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from vom_torchrl.config import COUNT, Interval
from vom_torchrl.errors import VomError
from vom_torchrl.keys import CONTEXT
from vom_torchrl.modules.agentwise_encoder import AgentwiseEncoder
from vom_torchrl.modules.attention_pool import attention_context
from vom_torchrl.opponents.pool import OpponentPool
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.training.context import Context
from vom_torchrl.variants.base import Variant, register_variant
from vom_torchrl.variants.embedding import load_model


@dataclass
class AttentionSettings:
    """The attention's sizes: its model width (query, keys, values and output) and its heads."""

    width: int = 64
    heads: int = 4

    limits: ClassVar[dict[str, Interval]] = dict.fromkeys(("width", "heads"), COUNT)

    def check(self) -> None:
        if self.width % self.heads:
            raise VomError(f"variant_settings.tom_attention.width ({self.width}) must be a multiple of heads "
                           f"({self.heads})")


@register_variant
class AttentionOpponentModel(Variant):
    """Actor and critics read multi-head attention over the opponents' embeddings ``z_i``, each from
    its own agent's trajectory so far (the ``vae_agents`` embedding network), queried by the
    learner's observation; TOM reads the team's one embedding instead. The actor's attention and
    the critics' are their own, trained by the actor's and the critics' losses (each twin critic
    has its own); the target networks hold copies, as they do of the rest."""

    name = "tom_attention"
    model_kind = "vae_agents"
    # an update at the thesis's sizes on predator-prey took 18 ms against TOM's and NOM's 9.5 (2 cores,
    # beside other work): the critics' attention has parameters, so the twin critics run under vmap,
    # not stacked (GumbelTD3Loss._critics); collection costs what TOM's does
    relative_cost = 2.0
    settings_class = AttentionSettings
    settings: AttentionSettings

    def context(self, pool: OpponentPool, config: TrainConfig) -> Context:
        from vom_torchrl.envs.opponent_embedding import OpponentEmbedding

        encoder = load_model(pool, config, self.model_kind)
        if not isinstance(encoder, AgentwiseEncoder):  # the kind's factory builds one
            raise VomError(f"{config.opponent_model} is not a per-agent embedding network")
        sizes = (pool.task.learner_obs_dim, encoder.n_agents, encoder.z_dim, self.settings.width, self.settings.heads)
        return Context(attention_context(*sizes), (CONTEXT,), self.settings.width,
                       env_transforms=lambda: [OpponentEmbedding(encoder)], critic_module=attention_context(*sizes))
