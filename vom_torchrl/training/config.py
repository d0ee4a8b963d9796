"""The schema of a training recipe; defaults are the thesis's (table 5.2) where it has them."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class TrainConfig:
    """Every key a training recipe may set (``recipes/*.yaml`` comment each one)."""

    # what to train
    imports: list[str] = field(default_factory=list)  # user modules that register variants or learners
    task: str = "speaker_listener"
    backend: str = "vmas"
    variant: str = "nom"
    learner: str = "gumbel_td3"  # the policy's loss: gumbel_td3 (thesis 4.3) | discrete_sac (TorchRL's)
    pool: str = "scripted"
    opponent_model: str | None = None  # a trained opponent model (.safetensors) for tom / grover / inference
    inference_inputs: list[str] = field(default_factory=lambda: ["observation", "action", "reward"])
    inference_actor_input: str = "embedding"  # the actor update's context: embedding (thesis 4.5) | inference
    inference_depth: int = 4  # thesis table 5.2: layers, the LSTM and the (loc, scale) head included
    inference_width: int = 200  # thesis table 5.2 ("layer size others")
    # the critics' context: z ~ q_psi recomputed on sampled episodes, z' ~ q_psi' at the next step
    # (thesis algorithm 2); false: the context the env computed at collection, stored in the replay
    inference_target_network: bool = True
    lr_inference: float = 1e-4  # thesis table 5.2
    grad_clip_inference: float = 0.2
    inference_batch_episodes: int | None = None  # episodes per inference update; None: batch_size // 25
    inference_warm_start_episodes: int = 0  # random-learner episodes the inference replay starts with
    inference_warm_start_updates: int = 0  # inference updates on them before the first frame
    seed: int = 0
    # collection: one batch is frames_per_batch frames over num_envs sub-environments
    num_envs: int = 10
    total_frames: int = 150_000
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
    # evaluation: greedy episodes, spread evenly over the pool (thesis: every 2500 steps, 100 episodes)
    eval_every: int = 2_500
    eval_episodes: int = 100
    # bookkeeping
    checkpoint_every: int = 10_000
    run_dir: str | None = None
    wandb: bool = False
    wandb_project: str = "vom-torchrl"
    threads: int = 1
    progress: bool = True
