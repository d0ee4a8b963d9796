"""What the variants that model the opponent from local information, trained end to end with the policy
(the thesis's future work 2) share: ``liam`` (Papoudakis et al. 2021) and ``one_step``.

Neither needs a pretrained model. A recurrent encoder over the learner's own
``(o, a_{t-1}, r_{t-1})`` runs in the env and gives the policy its context at every step; a
:class:`~vom_torchrl.objectives.ReconstructionLoss` trains it beside TD3, as its own learner with
its own optimiser group, on episodes sampled from the policy's replay. The critics and the actor
update read the embedding recomputed on those episodes by the current encoder; with
``detach_embedding: false`` their gradient reaches the encoder too (its own optimiser group in
the policy learner). Only the reconstruction loss reads opponent data, in training only.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from tensordict.nn import TensorDictModuleBase

from vom_torchrl.config import COUNT, NON_NEGATIVE, POSITIVE, Interval
from vom_torchrl.modules.context import CONTEXT, EmbeddingContext
from vom_torchrl.objectives.reconstruction import ReconstructionLoss
from vom_torchrl.opponents.pool import OpponentPool
from vom_torchrl.tasks import TaskSpec
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.training.context import Context
from vom_torchrl.training.learner import Learner, OptimiserGroup
from vom_torchrl.variants.base import Variant
from vom_torchrl.variants.local_inputs import check_local_inputs


@dataclass
class LocalEncoderSettings:
    """What ``liam`` and ``one_step`` share; the encoder's sizes are the inference network's."""

    inputs: list[str] = field(default_factory=lambda: ["observation", "action", "reward"])
    depth: int = 4  # encoder layers: input layer, LSTM, hidden layers, head
    width: int = 200
    z_dim: int = 10  # the VAE's embedding size (thesis 5.2.2)
    decoder_depth: int = 3  # linear layers of each decoder
    decoder_width: int = 200
    action_weight: float = 1.0  # of the cross-entropy on the opponents' one-hot actions
    lr: float = 1e-3
    grad_clip: float = 0.5
    update_every: int = 1  # one reconstruction update per this many policy updates
    # the policy's gradient stops at the embedding (LIAM's default): the encoder learns from the
    # reconstruction alone. false: the critics' and actor's losses train it too
    detach_embedding: bool = True

    limits: ClassVar[dict[str, Interval]] = {
        "depth": Interval(3),  # input layer, LSTM and head
        **dict.fromkeys(("width", "z_dim", "decoder_depth", "decoder_width", "update_every"), COUNT),
        "action_weight": NON_NEGATIVE,
        **dict.fromkeys(("lr", "grad_clip"), POSITIVE),
    }

    def check(self) -> None:
        check_local_inputs(self.inputs, "the encoder")


class LocalEncoderVariant(Variant):
    """The shared wiring; a subclass says how the encoder's embedding is decoded."""

    identifies = True
    relative_cost = 3.0
    #: a deterministic embedding (LIAM's) or a Gaussian one sampled when exploring (the ELBO's)
    point: ClassVar[bool]
    settings: LocalEncoderSettings

    def __init_subclass__(cls, *, name: str | None = None, point: bool | None = None,
                          settings_class: type[LocalEncoderSettings] | None = None, **kwargs) -> None:
        """A local-encoder variant is declared in its class line (``class Liam(LocalEncoderVariant,
        name="liam", point=True, settings_class=LiamSettings)``) or its body, as any variant; what
        it leaves out it inherits. Table 5.4 reads the encoder's own embedding (there is no
        embedding network), under the variant's name: its point ``z``, or the mean of a Gaussian one."""
        super().__init_subclass__(**kwargs)
        for key, value in (("name", name), ("point", point), ("settings_class", settings_class)):
            if value is not None:
                setattr(cls, key, value)
        cls.identification_keys = (None, (cls.name, "z" if cls.point else "loc"))

    def reconstruction_loss(self, encoder: TensorDictModuleBase, spec: TaskSpec) -> ReconstructionLoss:
        """The decoders over ``encoder``'s embedding and their loss (each subclass's own)."""
        raise NotImplementedError(f"{type(self).__name__} must say how its embedding is decoded")

    def context(self, pool: OpponentPool, config: TrainConfig) -> Context:
        from vom_torchrl.data.replay import SharedReplay
        from vom_torchrl.envs.opponent_embedding import OpponentEmbedding
        from vom_torchrl.envs.previous_step import PreviousActionReward
        from vom_torchrl.modules.opponent_model import make_local_encoder
        from vom_torchrl.objectives.recomputed_context import RecomputedContext

        settings = self.settings
        spec = pool.task
        encoder = make_local_encoder(spec, settings.inputs, settings.z_dim, settings.width, prefix=self.name,
                                     point=self.point, depth=settings.depth)
        loss = self.reconstruction_loss(encoder, spec)
        z_key = (self.name, "z")

        def auxiliaries(policy: Learner) -> list[Learner]:
            group = OptimiserGroup(self.name, ("loss_reconstruction",), list(loss.parameters()), settings.lr,
                                   settings.grad_clip)
            return [Learner(self.name, loss, [group], SharedReplay(policy.replay), policy.ready,
                            every=settings.update_every)]

        def policy_groups() -> list[OptimiserGroup]:  # the policy's gradient into the encoder
            if settings.detach_embedding:
                return []
            return [OptimiserGroup(f"{self.name}_encoder", (), list(encoder.parameters()), settings.lr,
                                   settings.grad_clip)]

        return Context(
            EmbeddingContext(in_key=z_key), (CONTEXT,), settings.z_dim,
            env_transforms=lambda: [PreviousActionReward(spec.learner_action_dim),
                                    OpponentEmbedding(encoder, prefix=self.name)],
            auxiliaries=auxiliaries,
            relabel=RecomputedContext(encoder, z_key=z_key, with_grad=not settings.detach_embedding),
            replay_keys=tuple(loss.in_keys),
            policy_groups=policy_groups,
        )
