"""The recurrent actor and critics (``recurrent: true``): the thesis's sequential architecture.

The thesis credits "the LSTM and the sequential experience replay" (sections 4.5 and 5.3.5):
its actor and critics read the history of the episode, not one observation. Here each of them gets
a memory of its own, an LSTM of ``recurrent_width`` units over the learner's own
``(o, a_{t-1}, r_{t-1})`` since the episode began (the inference network's inputs), read beside
the observation and whatever context the variant gives. So it composes with every variant:

* the actor's memory runs in the env, step by step, as the policy acts (nothing of the opponents'
  is read, so the policy still acts on local information alone);
* the policy's replay keeps whole episodes, and before every update both memories are recomputed
  on the sampled episodes by the current networks, with gradient, from a zero state at the episode
  start: training sees what execution computes (the variant's own relabel, if any, runs first);
* the actor loss trains the actor's memory through the actor; the critic loss trains the critics'
  memory, which the actor loss reads detached (TD3's actor loss trains the actor alone). The two
  twin critics share their memory. The next state's memories, which TD3's targets read, are the
  current networks' without gradient.
"""

from __future__ import annotations

from tensordict.nn import TensorDictModule, TensorDictSequential

from vom_torchrl.envs.opponent_embedding import OpponentEmbedding
from vom_torchrl.envs.previous_step import PreviousActionReward
from vom_torchrl.keys import LOCAL_INPUTS, MEMORY
from vom_torchrl.modules.context import EmbeddingContext
from vom_torchrl.modules.opponent_model import make_local_encoder
from vom_torchrl.objectives.recomputed_context import RecomputedContext, RelabelChain
from vom_torchrl.tasks import TaskSpec
from vom_torchrl.training.config import TrainConfig
from vom_torchrl.training.context import Context
from vom_torchrl.training.learner import OptimiserGroup

ACTOR_MEMORY, CRITIC_MEMORY = "actor_memory", "critic_memory"


def with_recurrent_memory(context: Context, spec: TaskSpec, config: TrainConfig) -> Context:
    """``context`` with the actor's and the critics' memories added to what they read."""
    def env_transforms() -> list:  # the actor's memory steps in the env once a_{t-1} and r_{t-1} are written
        transforms = context.env_transforms()
        if not any(isinstance(t, PreviousActionReward) for t in transforms):
            transforms.insert(0, PreviousActionReward(spec.learner_action_dim))
        return [*transforms, OpponentEmbedding(actor_memory, prefix=ACTOR_MEMORY)]

    width = config.recurrent_width

    def memory(prefix: str) -> TensorDictSequential:  # the inference network's inputs; input layer, LSTM, head
        return make_local_encoder(spec, list(LOCAL_INPUTS), z_dim=width, width=width, prefix=prefix, point=True)

    actor_memory, critic_memory = memory(ACTOR_MEMORY), memory(CRITIC_MEMORY)
    actor_z, critic_z = (ACTOR_MEMORY, "z"), (CRITIC_MEMORY, "z")
    relabels = [RecomputedContext(actor_memory, z_key=actor_z, with_grad=True),
                RecomputedContext(critic_memory, z_key=critic_z, with_grad=True)]
    if isinstance(context.relabel, RelabelChain):
        relabels = [*context.relabel.contexts, *relabels]
    elif context.relabel is not None:
        relabels = [context.relabel, *relabels]

    def policy_groups() -> list[OptimiserGroup]:
        return [*context.policy_groups(),
                OptimiserGroup(ACTOR_MEMORY, (), list(actor_memory.parameters()), config.lr_actor, config.grad_clip,
                               every=config.actor_update_every),
                OptimiserGroup(CRITIC_MEMORY, (), list(critic_memory.parameters()), config.lr_critic,
                               config.grad_clip)]

    def reading(memory_key: tuple[str, str], variant: TensorDictModule | None) -> TensorDictModule:
        read = EmbeddingContext(in_key=memory_key, out_key=MEMORY)
        return read if variant is None else TensorDictSequential(variant, read)

    return Context(
        reading(actor_z, context.module), (*context.keys, MEMORY), context.dim + width,
        env_transforms=env_transforms,
        actor_module=reading(actor_z, context.actor_module or context.module),
        critic_module=reading(critic_z, context.critic_module or context.module),
        auxiliaries=context.auxiliaries,
        relabel=RelabelChain(*relabels),
        replay_keys=context.replay_keys,
        policy_groups=policy_groups,
        policy_networks=(*context.policy_networks, actor_memory, critic_memory),
        critic_only_keys=(*context.critic_only_keys, critic_z),
    )
