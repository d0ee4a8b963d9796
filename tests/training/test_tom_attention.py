"""``tom_attention``: the per-agent embedding network (``vae_agents``) embeds each opponent from its
own trajectory with one set of weights, its fast paths compute what stepping it computes, the
attention over the embeddings does not depend on the opponents' order, and actor and critics
each train an attention of their own."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torchrl.modules import set_recurrent_mode

from vom_torchrl.data.opponent_dataset import collect_opponent_dataset
from vom_torchrl.envs import make_env
from vom_torchrl.errors import VomError
from vom_torchrl.modules.agentwise_encoder import AgentwiseEncoder
from vom_torchrl.modules.attention_pool import AttentionPool
from vom_torchrl.modules.opponent_model import OPP_ACTION, OPP_OBS, encode_episodes, encode_step, encoder_sizes
from vom_torchrl.opponent_models.config import OpponentModelConfig
from vom_torchrl.opponent_models.store import save_opponent_model
from vom_torchrl.opponent_models.train import train_opponent_model
from vom_torchrl.opponents.pool import OpponentPool
from vom_torchrl.opponents.reference import reference_learner
from vom_torchrl.tasks import get_task
from vom_torchrl.train.run import check_config, learner_setup
from vom_torchrl.training.config import TrainConfig

N, OBS, ACT, Z, WIDTH = 3, 5, 4, 2, 8
#: the layers of an AttentionPool, as its parameters' keys name them
ATTENTION_LAYERS = ("query", "key", "value", "out")


def _encoder() -> AgentwiseEncoder:
    torch.manual_seed(0)
    return AgentwiseEncoder(N, OBS, ACT, Z, WIDTH)


def _sequences(batch: int, steps: int, starts: list[int]) -> TensorDict:
    """``[batch, steps]`` opponent data of ``N`` agents; episodes start at the steps ``starts``."""
    torch.manual_seed(1)
    is_init = torch.zeros(batch, steps, 1, dtype=torch.bool)
    is_init[:, starts] = True
    return TensorDict({OPP_OBS: torch.randn(batch, steps, N, OBS), OPP_ACTION: torch.randn(batch, steps, N, ACT),
                       "is_init": is_init}, [batch, steps])


def _stepped(encoder: AgentwiseEncoder, data: TensorDict) -> torch.Tensor:
    """``loc`` step by step, as the env transform runs it."""
    h = c = torch.zeros(data.shape[0], 1, N * WIDTH)
    locs = []
    for t in range(data.shape[1]):
        outputs, h, c = encode_step(encoder, data[:, t], h, c)
        locs.append(outputs[("embedding", "loc")])
    return torch.stack(locs, 1)


@pytest.mark.parametrize("starts", [[0], [0, 4]], ids=["whole episodes", "an episode starting mid-sequence"])
def test_the_sequence_paths_compute_what_stepping_computes(starts: list[int]) -> None:
    encoder, data = _encoder(), _sequences(4, 7, starts)
    stepped = _stepped(encoder, data)
    torch.testing.assert_close(encode_episodes(encoder, data).get(("embedding", "loc")), stepped)
    with set_recurrent_mode(True):
        torch.testing.assert_close(encoder(data.copy()).get(("embedding", "loc")), stepped)
    assert stepped.shape == (4, 7, N * Z) and encoder_sizes(encoder) == (N * Z, N * WIDTH)


def test_each_agents_embedding_reads_its_own_agent_alone() -> None:
    """Permuting the agents permutes their embeddings, and changing agent 0 moves ``z_0`` only."""
    encoder, data = _encoder(), _sequences(2, 5, [0])
    loc = encode_episodes(encoder, data).get(("embedding", "loc")).unflatten(-1, (N, Z))
    order = [2, 0, 1]
    permuted = data.clone()
    for key in (OPP_OBS, OPP_ACTION):
        permuted.set(key, data.get(key)[:, :, order])
    torch.testing.assert_close(encode_episodes(encoder, permuted).get(("embedding", "loc")).unflatten(-1, (N, Z)),
                               loc[:, :, order])
    changed = data.clone()
    changed.get(OPP_OBS)[:, :, 0] += 1.0
    moved = encode_episodes(encoder, changed).get(("embedding", "loc")).unflatten(-1, (N, Z))
    assert not torch.allclose(moved[:, :, 0], loc[:, :, 0])
    torch.testing.assert_close(moved[:, :, 1:], loc[:, :, 1:])


def test_the_attention_does_not_depend_on_the_opponents_order() -> None:
    torch.manual_seed(0)
    pool = AttentionPool(obs_dim=6, n_agents=N, z_dim=Z, width=8, heads=2)
    observation, z = torch.randn(5, 1, 6), torch.randn(5, N, Z)
    out = pool(observation, z.flatten(-2))
    torch.testing.assert_close(pool(observation, z[:, [1, 2, 0]].flatten(-2)), out)
    assert out.shape == (5, 1, 8)


@pytest.fixture(scope="module")
def per_agent_model(tmp_path_factory: pytest.TempPathFactory) -> str:
    """A tiny ``vae_agents`` network on predator-prey's shipped teams."""
    pool = OpponentPool.shipped(get_task("predator_prey"), "maddpg")

    def factory(num_envs: int, ids: list[int], seed: int):
        return make_env("predator_prey", "vmas", num_envs, pool, seed=seed, opponent_id=ids)

    dataset = collect_opponent_dataset(factory, pool.task, "maddpg", len(pool), 4, reference_learner(pool),
                                       "fleeing prey", held_out_fraction=0.25)
    config = OpponentModelConfig(kind="vae_agents", steps=5, width=16, z_dim=4, log_every=5)
    folder = tmp_path_factory.mktemp("vae_agents")
    return str(save_opponent_model(folder / "vae_agents", train_opponent_model(dataset, config), dataset, config))


def _config(model: str, run_dir: Path) -> TrainConfig:
    return TrainConfig(task="predator_prey", pool="maddpg", variant="tom_attention", opponent_model=model, num_envs=5,
                       batch_size=16, replay_capacity=500, depth=2, width=16, warmup_frames=0, progress=False,
                       run_dir=str(run_dir), variant_settings={"tom_attention": {"width": 8, "heads": 2}})


def test_actor_and_critics_each_train_an_attention_of_their_own(per_agent_model: str, tmp_path: Path) -> None:
    setup = learner_setup(_config(per_agent_model, tmp_path / "run"))
    learner = setup.learners[0]
    loss = learner.loss
    actor_attention = [k for k in loss.actor_network_params.keys(True, True) if k[-2] in ATTENTION_LAYERS]
    critic_attention = [k for k in loss.qvalue_network_params.keys(True, True) if k[-2] in ATTENTION_LAYERS]
    assert actor_attention and critic_attention
    env = setup.env
    with torch.no_grad():
        rollout = env.rollout(25, setup.policy, break_when_any_done=False)
    learner.store(rollout.reshape(-1))
    before = {k: v.detach().clone() for k, v in [*loss.actor_network_params.items(True, True),
                                                  *loss.qvalue_network_params.items(True, True)]}
    learner.update(0)
    after = dict([*loss.actor_network_params.items(True, True), *loss.qvalue_network_params.items(True, True)])
    for key in [*actor_attention, *critic_attention]:
        assert not torch.equal(after[key], before[key]), key
    assert rollout.get(("agent", "context")).shape == (5, 25, 1, 8)


def test_a_width_that_the_heads_do_not_divide_is_refused() -> None:
    with pytest.raises(VomError, match=r"variant_settings.tom_attention.width \(10\) must be a multiple of heads"):
        check_config(TrainConfig(task="predator_prey", variant="tom_attention",
                                 variant_settings={"tom_attention": {"width": 10, "heads": 4}}))
