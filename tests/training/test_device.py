"""The ``device`` key: one check refuses what cannot run, and every tensor follows the config's device.

No GPU is needed to test the second part. Each run below trains on the CPU while torch's default
device is ``meta``: networks, envs and replays are put on ``config.device`` on purpose, so any
tensor or spec made without naming a device becomes a meta tensor, and the first operation that
mixes it with the run's CPU tensors fails. On a GPU the same omission would put a CPU tensor
beside CUDA ones, which is the failure this catches.
"""

from __future__ import annotations

import pytest
import torch

from tests.training.test_opponent_model import inference
from vom_torchrl.envs.make_env import check_device
from vom_torchrl.errors import VomError
from vom_torchrl.train.run import learner_setup, train
from vom_torchrl.training.evaluate import evaluate

#: integration checks: a training run per variant; `pytest -m "not slow"` leaves them out
pytestmark = pytest.mark.slow


@pytest.mark.parametrize(
    ("device", "backend", "cuda", "message"),
    [
        ("mps", "vmas", False, "device 'mps': only cpu and cuda are supported"),
        ("gpu!", "vmas", False, "unknown device 'gpu!'; use cpu, cuda or cuda:N"),
        ("cuda", "mpe2", True, "device 'cuda' needs backend vmas: the mpe2 backend steps on the CPU"),
        ("cuda", "vmas", False, "device 'cuda': torch .* sees no CUDA GPU on this machine"),
        ("cuda:3", "vmas", True, r"device 'cuda:3': this machine has 1 CUDA device\(s\)"),
    ],
)
def test_a_device_that_cannot_run_is_refused_in_one_line(device: str, backend: str, cuda: bool, message: str,
                                                          monkeypatch: pytest.MonkeyPatch, tiny) -> None:
    monkeypatch.setattr(torch.cuda, "is_available", lambda: cuda)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: int(cuda))
    with pytest.raises(VomError, match=message):
        check_device(device, backend)
    with pytest.raises(VomError, match=message):  # before anything is built
        train(tiny(device=device, backend=backend))


def test_the_cpu_is_the_default_and_is_accepted_on_both_backends() -> None:
    assert check_device("cpu", "mpe2") == check_device("cpu", "vmas") == torch.device("cpu")


@pytest.mark.parametrize(
    ("name", "settings"),
    [
        ("nom", {}),
        ("oracle_id", {}),
        ("tom", {}),
        ("grover", {}),
        ("inference", inference(target_network=True, warm_start_episodes=4, warm_start_updates=2)),
        ("nom", {"learner": "discrete_sac"}),
    ],
)
def test_every_tensor_of_a_run_follows_the_config_device(name: str, settings: dict, saved_models, tiny) -> None:
    """Stepping, storing, warm start, updates, targets, evaluation and a checkpoint round trip: our
    code under a ``meta`` default device. TorchRL's collector is left out, because it makes its
    bookkeeping tensors on the default device by design. ``env.rollout`` collects instead."""
    config = {"variant": name, **settings}
    if config["variant"] in ("tom", "grover", "inference"):
        config["opponent_model"] = str(saved_models["grover" if config["variant"] == "grover" else "vae"])
    config = tiny(**config)
    setup = learner_setup(config)
    with torch.device("meta"):  # anything made without a device is made here, and fails beside the CPU's
        for learner in setup.learners:
            learner.warm_start()
        for _ in range(2):
            with torch.no_grad():  # as the collector collects
                batch = setup.env.rollout(50, setup.policy, break_when_any_done=False, auto_reset=True)
            for learner in setup.learners:
                learner.store(batch)
        outputs = [learner.update(i) for i in range(2) for learner in setup.learners]
        returns = evaluate(setup.eval_env, setup.policy, 25, seed=1)
        for learner in setup.learners:
            learner.load_state_dict(learner.state_dict())
    tensors = [*(t for out in outputs for t in out.values()), *(p for learner in setup.learners
                                                                for p in learner.loss.parameters())]
    assert {t.device.type for t in tensors} == {"cpu"}
    assert all(torch.isfinite(t).all() for out in outputs for t in out.values())
    assert "eval/return_mean" in returns


@pytest.mark.parametrize("pool", ["scripted", "thesis"])
def test_every_env_steps_on_the_config_device(task: str, pool: str) -> None:
    """Every task's learner view, with the transforms the variants add, under a ``meta`` default."""
    from vom_torchrl.envs import make_env
    from vom_torchrl.envs.previous_step import PreviousActionReward
    from vom_torchrl.tasks import get_task

    env = make_env(task, "vmas", num_envs=3, pool=pool, seed=0, device="cpu")
    env.append_transform(PreviousActionReward(get_task(task).learner_action_dim))
    with torch.device("meta"):
        rollout = env.rollout(30, break_when_any_done=False)  # past an episode end: resets included
    assert {t.device.type for t in rollout.values(True, True)} == {"cpu"}


def test_a_pool_team_trains_on_the_config_device(tiny) -> None:
    """Pool pretraining builds its team where the config says, and updates it there."""
    from vom_torchrl.pretraining.maddpg import team_setup

    setup = team_setup(tiny(task="predator_prey"))
    learner = setup.learner
    with torch.device("meta"):
        with torch.no_grad():
            batch = setup.env.rollout(60, setup.policy, break_when_any_done=False)
        learner.store(batch)
        out = learner.update(0)
    assert {t.device.type for t in out.values()} == {"cpu"}


def test_the_reference_listeners_play_on_the_config_device(tiny) -> None:
    """The floor and ceiling a speaker-listener report draws are played on the run's device."""
    from vom_torchrl.pretraining.references import reference_returns

    with torch.device("meta"):
        returns = reference_returns(tiny(pool="cyclic3"))
    assert set(returns) == {"centroid listener", "decoding listener"}
    assert returns["decoding listener"] > returns["centroid listener"]
