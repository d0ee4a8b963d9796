"""The schema of a training recipe; defaults are the thesis's (table 5.2) where it has them."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

from vom_torchrl.config import COUNT, NON_NEGATIVE, POSITIVE, PROBABILITY, SEED, UNIT, Interval
from vom_torchrl.envs.make_env import Backend


@dataclass
class TrainConfig:
    """Every key a training recipe may set, with its default and its comment: the one place each
    default is written (a recipe carries only what it changes, ``tests/test_recipes.py``)."""

    # what to train
    imports: list[str] = field(default_factory=list)  # user modules that register variants or learners
    task: str = "speaker_listener"
    backend: Backend = "vmas"  # mpe2 | vmas; another value is refused when the recipe is read
    variant: str = "nom"
    learner: str = "gumbel_td3"  # the policy's loss: gumbel_td3 (thesis 4.3) | discrete_sac (TorchRL's)
    pool: str = "scripted"
    # each sub-environment redraws its opponent at every step with this probability (0: one member
    # per episode, the thesis's setting); training and evaluation episodes alike
    switch_prob: float = 0.0
    opponent_model: str | None = None  # a trained opponent model (.safetensors) for tom / grover / inference
    # each variant's own settings, by variant name: e.g. {inference: {inputs: [observation]}} (the
    # settings class of each variant in variants/ says which keys and their defaults)
    variant_settings: dict[str, Any] = field(default_factory=dict)
    seed: int = 0
    # collection: one batch is frames_per_batch frames over num_envs sub-environments
    num_envs: int = 10
    total_frames: int = 150_000
    # a second budget, in seconds of training wall clock (every sitting, evaluation left out): the
    # run ends at the first batch that reaches it, evaluated once more. For schedule sweeps, which
    # compare schedules at equal wall clock; the frames it reaches depend on the machine, so such a
    # run is not reproducible frame for frame
    time_limit_s: float | None = None
    frames_per_batch: int = 250
    warmup_frames: int = 2_500
    # updates: updates_per_batch gradient steps after every batch (thesis: batch 100)
    updates_per_batch: int = 250
    batch_size: int = 100
    replay_capacity: int = 150_000
    actor_update_every: int = 1
    # TD3 (thesis table 5.2)
    gamma: float = 0.99
    tau: float = 0.01
    lr_actor: float = 1e-4
    lr_critic: float = 1e-3
    depth: int = 4
    width: int = 200
    grad_clip: float = 0.5
    logit_regularization: float = 1e-3
    normalize_rewards: bool = True
    # the Gumbel-softmax temperature of gumbel_td3's actor (the thesis samples at 1); with
    # gumbel_temperature_end set, it anneals linearly to that value over gumbel_anneal_frames
    # collected frames, then stays there
    gumbel_temperature: float = 1.0
    gumbel_temperature_end: float | None = None
    gumbel_anneal_frames: int = 0
    # the thesis's sequential architecture (4.5, 5.3.5: "the LSTM and the sequential experience
    # replay"): actor and critics each read an LSTM of recurrent_width units over the learner's own
    # (o, a_{t-1}, r_{t-1}) since the episode began, besides what the variant gives them, trained on
    # whole sampled episodes. gumbel_td3 only; off, the feed-forward networks of every arm so far
    recurrent: bool = False
    recurrent_width: int = 64  # not given in the thesis
    # pool pretraining only (variant maddpg): the weight of the reward shaping that trains each
    # member's team toward its own convention (pretraining/conventions.py); 0 trains on the task's
    # reward alone, as the shipped maddpg pools were
    convention_weight: float = 0.0
    # which of the task's convention families (pretraining/conventions.py); None: the task's first
    convention: str | None = None
    # evaluation: greedy episodes, spread evenly over the pool (thesis: every 2500 steps, 100 episodes)
    eval_every: int = 2_500
    eval_episodes: int = 100
    # bookkeeping
    checkpoint_every: int = 10_000
    run_dir: str | None = None
    wandb: bool = False
    wandb_project: str = "vom-torchrl"
    threads: int = 1
    # the policy learner's loss through torch.compile (eager where it cannot be; part of the run's
    # identity, since compiled and eager agree to rounding only). Off: on the 2-core CPU measured,
    # compiled updates ran 10-20% slower than eager (docs/performance.md, "torch.compile: built,
    # measured, off by default")
    compile: bool = False
    # where VMAS, the networks and the replays live: cpu (the default) | cuda | cuda:N (vmas only;
    # mpe2 steps numpy on the CPU). The opponent models are trained on the CPU either way.
    device: str = "cpu"
    progress: bool = True

    #: the values each numeric key may take (checked as the recipe is read, see config.check_values)
    limits: ClassVar[dict[str, Interval]] = {
        **dict.fromkeys(("num_envs", "total_frames", "frames_per_batch", "updates_per_batch", "batch_size",
                         "replay_capacity", "actor_update_every", "depth", "width", "eval_every",
                         "eval_episodes", "checkpoint_every", "threads", "recurrent_width"), COUNT),
        **dict.fromkeys(("warmup_frames", "logit_regularization", "gumbel_anneal_frames", "convention_weight"),
                        NON_NEGATIVE),
        "seed": SEED,
        **dict.fromkeys(("lr_actor", "lr_critic", "grad_clip", "time_limit_s", "gumbel_temperature",
                         "gumbel_temperature_end"), POSITIVE),
        **dict.fromkeys(("gamma", "tau"), UNIT),
        "switch_prob": PROBABILITY,
    }
