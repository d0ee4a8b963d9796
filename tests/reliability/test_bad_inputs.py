"""Every bad input a hostile user tried ends with one line on stderr naming the problem, exit code 2,
and nothing in the folders the command was pointed at changed.

Each case is a command line (``{tmp}`` stands for the test's folder, ``{run}`` for a finished tiny
training run copied there, ``{inputs}`` for the bad files :func:`_inputs` writes) and a fragment
of the one line it must print.
"""

from __future__ import annotations

import errno
import hashlib
import json
import shutil
from dataclasses import asdict
from pathlib import Path

import pytest
from safetensors.torch import save_file

from tests.training.conftest import TINY
from vom_torchrl.cli import main
from vom_torchrl.errors import MESSAGE_LIMIT
from vom_torchrl.opponents.pool import OpponentPool
from vom_torchrl.tasks import get_task

TRAIN = [f"{k}={v}" for k, v in TINY.items()]
TINY_RUN = """
seeds: [0]
jobs: 1
progress: false
dataset_episodes: 2
arms: [nom]
identification_episodes: 10
iicr_episodes: 6
opponent_model: {steps: 2, width: 16, z_dim: 4, log_every: 1}
train: {num_envs: 2, total_frames: 200, frames_per_batch: 50, warmup_frames: 100, updates_per_batch: 2,
        batch_size: 32, replay_capacity: 400, depth: 2, width: 16, eval_every: 100, eval_episodes: 6,
        checkpoint_every: 100}
"""

CASES: list[tuple[str, list[str], str]] = [
    # values only torch, numpy or torchrl would have rejected, or nobody
    ("gamma above 1", ["train", "gamma=5"], "gamma must be in (0, 1], got 5.0"),
    ("gamma zero", ["train", "gamma=0"], "gamma must be in (0, 1], got 0.0"),
    ("tau above 1", ["train", "tau=1.5"], "tau must be in (0, 1], got 1.5"),
    ("negative lr", ["train", "lr_actor=-1"], "lr_actor must be above 0, got -1.0"),
    ("zero critic lr", ["train", "lr_critic=0"], "lr_critic must be above 0, got 0.0"),
    ("negative seed", ["train", "seed=-1"], "seed must be in [0, 9223372036854775807], got -1"),
    ("negative warmup", ["train", "warmup_frames=-10"], "warmup_frames must be at least 0, got -10"),
    ("negative clipping", ["train", "grad_clip=-1"], "grad_clip must be above 0, got -1.0"),
    ("negative regulariser", ["train", "logit_regularization=-0.1"], "logit_regularization must be at least 0"),
    ("zero eval episodes", ["train", "eval_episodes=0"], "eval_episodes must be at least 1, got 0"),
    ("zero sub-environments", ["train", "num_envs=0"], "num_envs must be at least 1, got 0"),
    ("zero updates", ["train", "updates_per_batch=0"], "updates_per_batch must be at least 1"),
    ("batch above replay", ["train", "batch_size=5000", "replay_capacity=100"], "larger than the replay holds"),
    ("inference lr", ["train", "variant=inference", "variant_settings.inference.lr=-1"],
     "variant_settings.inference.lr must be above 0, got -1.0"),
    ("unknown learner", ["train", "learner=ppo"], "unknown learner 'ppo'"),
    ("unknown task", ["train", "task=chess"], "unknown task 'chess'"),
    ("unknown key", ["train", "learning_rate=3"], "Key 'learning_rate' not in 'TrainConfig'"),
    ("wrong type", ["train", "num_envs=many"],
     "num_envs: Value 'many' of type 'str' could not be converted to Integer"),
    ("not key=value", ["train", "gamma"], "overrides must look like key=value"),
    # recipes and overrides that do not parse
    ("recipe YAML syntax", ["train", "--config", "{inputs}/syntax.yaml"], "cannot read recipe"),
    ("recipe is a list", ["train", "--config", "{inputs}/list.yaml"], "is not a mapping of keys"),
    ("recipe not found", ["train", "--config", "{inputs}/none.yaml"], "recipe not found"),
    ("interpolation", ["train", "lr_actor=${nope}"], "lr_actor: Interpolation key 'nope' not found"),
    ("override YAML syntax", ["train", "variant_settings={a: [1"], "bad override 'variant_settings={a: [1'"),
    # resuming and reusing a run folder
    ("resume empty checkpoint", ["train", "--resume", "--config", "{run}/config.yaml"], "is empty"),
    ("resume checkpoint with a flipped byte",
     ["train", "--resume", "--config", "{run}/config.yaml", "total_frames=600"],
     "checkpoint.pt is damaged (its contents do not match their digest)"),
    ("resume checkpoint cut short", ["train", "--resume", "--config", "{run}/config.yaml", "total_frames=600"],
     "checkpoint.pt is not a vom-torchrl checkpoint of format 5 (no digest)"),
    ("resume metrics cut short", ["train", "--resume", "--config", "{run}/config.yaml", "total_frames=600"],
     "but the checkpoint is at frame 400: rows were lost"),
    ("resume with other gamma", ["train", "--resume", "--config", "{run}/config.yaml", "gamma=0.5"],
     "belongs to another run: gamma=0.99 (this run: 0.5)"),
    ("train into a used folder", ["train", "--config", "{run}/config.yaml"], "already holds a run"),
    ("resume without checkpoint", ["train", "--resume", "run_dir={tmp}/fresh"], "checkpoint not found"),
    ("plot damaged config", ["plot", "{run}", "--out", "{tmp}/c.png"], "config.yaml in"),
    ("plot damaged metrics", ["plot", "{run}", "--out", "{tmp}/c.png"], "metrics.csv in"),
    ("resume damaged metrics", ["train", "--resume", "--config", "{run}/config.yaml", "total_frames=600"],
     "damaged metrics.csv in"),
    ("plot no run", ["plot", "{tmp}/nothing", "--out", "{tmp}/c.png"], "no metrics.csv in"),
    # names and file systems
    ("run_dir is a file", ["train", "run_dir={inputs}/syntax.yaml"], "syntax.yaml"),
    ("run_dir unwritable", ["train", "run_dir=/proc/vom/run"], "/proc/vom"),
    ("run name wandb refuses", ["train", "wandb=true", "run_dir={tmp}/a:b"], "run name 'a:b'"),
    ("plot out unwritable", ["plot", "{run}", "--out", "/proc/vom/c.png"], "/proc/vom"),
    ("disk full", ["train", "run_dir={tmp}/full"], "No space left on device"),
    ("pools into a file", ["make-scripted-pools", "--directory", "{inputs}/syntax.yaml"], "syntax.yaml"),
    ("pools unwritable", ["make-scripted-pools", "--directory", "/proc/vom"], "/proc/vom"),
    # damaged pools and models
    ("pool not found", ["train", "pool={inputs}/none.json"], "opponent pool file not found"),
    ("pool wrong shape", ["train", "pool={inputs}/shape.json"], "do not fit policy kind 'speaker_code'"),
    ("pool wrong dtype", ["train", "pool={inputs}/dtype.json"], "do not fit policy kind 'speaker_code'"),
    ("pool wrong values", ["train", "pool={inputs}/values.json"], "do not fit policy kind 'speaker_code'"),
    ("empty pool", ["train", "pool={inputs}/empty.json"], "has no members"),
    ("members not a list", ["train", "pool={inputs}/members.json"], "members must be a list, got 'abc'"),
    ("pool task not a string", ["train", "pool={inputs}/task_list.json"], "task must be a string, got ['speaker"),
    ("pool size a string", ["train", "pool={inputs}/size_text.json"], "size must be an integer, got '5'"),
    ("pool kind an object", ["train", "pool={inputs}/kind_object.json"], "kind must be a string, got {"),
    ("model z_dim a word", ["train", "variant=tom", "opponent_model={inputs}/model_zdim.safetensors"],
     "z_dim must be an integer, got 'four'"),
    ("model z_dim negative", ["train", "variant=tom", "opponent_model={inputs}/model_negative.safetensors"],
     "z_dim must be in [1, 4096], got -4"),
    ("model width past any network", ["train", "variant=tom", "opponent_model={inputs}/model_width.safetensors"],
     "width must be in [1, 65536], got 1000000000000"),
    ("version a string", ["train", "pool={inputs}/version.json"], "version must be an integer, got '1'"),
    ("pickle as pool", ["train", "pool={inputs}/pickle.json"], "corrupt opponent pool tensors"),
    ("damaged model manifest", ["train", "variant=tom", "opponent_model={inputs}/model.safetensors"],
     "opponent model manifest"),
    # the main job's own keys
    ("unknown device", ["train", "device=tpu"], "unknown device 'tpu'; use cpu, cuda or cuda:N"),
    ("mpe2 on a GPU", ["train", "backend=mpe2", "device=cuda"], "device 'cuda' needs backend vmas"),
    ("a GPU this machine lacks", ["run", "train.device=cuda:7", "out={tmp}/pipe"], "device 'cuda:7': "),
    ("held-out fraction", ["run", "held_out_fraction=1.5"], "held_out_fraction must be in [0, 1), got 1.5"),
    ("dataset episodes", ["run", "dataset_episodes=0"], "dataset_episodes must be at least 1, got 0"),
    ("model kind", ["run", "opponent_model.kind=xyz"], "opponent_model.kind: unknown opponent model kind 'xyz'"),
    ("model lr", ["run", "opponent_model.lr=-1"], "opponent_model.lr must be above 0"),
    ("model beta", ["run", "opponent_model.beta=-1"], "opponent_model.beta must be at least 0"),
    ("nested gamma", ["run", "train.gamma=5"], "train.gamma must be in (0, 1]"),
    ("jobs", ["run", "jobs=0"], "jobs must be at least 1, got 0"),
    ("without the vmas extra", ["run"], "backend 'vmas' needs vmas, which is not installed: pip install "
     "'vom-torchrl[vmas]', or run on mpe2: backend=mpe2 (vom run: train.backend=mpe2)"),
    ("without the vmas extra, train", ["train", "backend=vmas"], "pip install 'vom-torchrl[vmas]'"),
    ("without the wandb extra", ["train", "wandb=true"], "wandb: true needs wandb, which is not installed"),
    ("seed past 64 bits", ["train", "seed=9223372036854775808"], "seed must be in [0, 9223372036854775807]"),
    ("pretrain negative seed", ["pretrain-pool", "spread", "--seeds", "-5", "3"], "--seeds must be distinct, each in"),
    ("networks no machine holds", ["train", "width=100000000000"], "this config needs at least"),
    ("evaluation envs no machine holds", ["train", "eval_episodes=100000000000"], "(envs: "),
    ("a replay no machine holds", ["train", "replay_capacity=100000000000"], "(replay: "),
    ("infinite learning rate", ["train", "lr_actor=inf"], "lr_actor must be above 0, got inf"),
    ("a pool name of 50,000 characters", ["train", "pool=" + "x" * 50_000], "characters cut"),
    ("a recipe of over a megabyte", ["train", "--config", "{inputs}/huge.yaml"], "a recipe is at most 1,000,000"),
    ("a config that is not a recipe", ["train", "--config", "{inputs}/passwd"], "characters cut"),
    ("a dataset too small for the VAE", ["run", "dataset_episodes=1", "arms=[tom]"],
     "dataset_episodes=1 leaves 0 training episode(s) per member after 1 held out"),
    ("holdout out of range", ["run", "holdout=3"], "holdout must name a member of pool 'cyclic3' (0 to 2), got 3"),
    ("holdout of a selection", ["run", "pool=cyclic3:0,1", "holdout=0"], "pool 'cyclic3:0,1' is already a selection"),
    ("unknown eval pool", ["run", "eval_pools=[nosuchpool]"], "nosuchpool"),
    ("eval pool episodes", ["run", "eval_pool_episodes=0"], "eval_pool_episodes must be at least 1"),
    ("duplicate seeds", ["run", "seeds=[0,0]"], "seeds lists 0 more than once"),
    ("unknown arm", ["run", "arms=[tomm]"], "unknown arm 'tomm'"),
    ("identification episodes", ["run", "identification_episodes=0"], "identification_episodes must be at least 1"),
    ("out is a file", ["run", "out={inputs}/syntax.yaml", "arms=[nom]"], "syntax.yaml"),
    ("damaged dataset manifest", ["run", "out={tmp}/pipe", "arms=[nom]"], "dataset manifest"),
    ("arm name not plain", ["run", "arms=[../x]", "define_arms={../x: {variant: nom}}"],
     "arm name '../x' is not a plain name"),
    ("arm with bad gamma", ["run", "arms=[hot]", "define_arms={hot: {variant: nom, gamma: 3}}"],
     "arm 'hot': train.gamma must be in (0, 1], got 3.0"),
    ("negative warm start", ["train", "variant=inference", "variant_settings.inference.warm_start_episodes=-1"],
     "variant_settings.inference.warm_start_episodes must be at least 0, got -1"),
    ("pool subset out of range", ["train", "pool=scripted:9"], "cannot take the subset [9]"),
    ("zero budget", ["train", "total_frames=0"], "total_frames must be at least 1, got 0"),
    ("pretrain gamma", ["pretrain-pool", "spread", "gamma=2"], "gamma must be in (0, 1], got 2.0"),
    ("pretrain a team the extended pool holds",
     ["pretrain-pool", "predator_prey", "--seeds", "0", "--extend", "maddpg"],
     "--extend maddpg already holds the teams of seed 0; leave them out of --seeds"),
    ("pretrain extending no shipped pool", ["pretrain-pool", "predator_prey", "--seeds", "9", "--extend", "nosuch"],
     "no shipped pool 'nosuch' for task predator_prey"),
    ("pretrain extending a scripted pool", ["pretrain-pool", "predator_prey", "--seeds", "9", "--extend", "scripted"],
     "--extend scripted: a predator_prey pool of kind"),
]


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny finished training run; every case that needs one gets its own copy."""
    from vom_torchrl.train.run import train
    from vom_torchrl.training.config import TrainConfig

    run = tmp_path_factory.mktemp("finished") / "run"
    train(TrainConfig(**{**TINY, "run_dir": str(run)}))
    return run


def _inputs(folder: Path) -> None:
    """The bad files the cases point at."""
    folder.mkdir()
    (folder / "syntax.yaml").write_text("gamma: [0.9\n")
    (folder / "list.yaml").write_text("- gamma: 0.9\n")
    (folder / "tiny_run.yaml").write_text(TINY_RUN)
    (folder / "huge.yaml").write_text("".join(f"key_{i}: {i}\n" for i in range(80_000)))
    (folder / "passwd").write_text("".join(f"user{i}:x:{i}:{i}:User {i}:/home/user{i}:/bin/sh\n" for i in range(60)))
    pool = OpponentPool.shipped(get_task("speaker_listener"))
    manifest = pool.manifest()
    codes = pool.params["code"]

    def write_pool(name: str, params: dict, **changes) -> None:
        save_file({k: v.contiguous() for k, v in params.items()}, str(folder / f"{name}.safetensors"))
        (folder / f"{name}.json").write_text(json.dumps({**manifest, "name": name, **changes}))

    write_pool("shape", {"code": codes[:, :2]})
    write_pool("dtype", {"code": codes.float()})
    write_pool("values", {"code": codes + 40})
    write_pool("empty", {"code": codes[:0]}, members=[], size=0)
    write_pool("members", {"code": codes}, members="abc", size=3)
    write_pool("version", {"code": codes}, version="1")
    write_pool("task_list", {"code": codes}, task=["speaker_listener"])
    write_pool("size_text", {"code": codes}, size="5")
    write_pool("kind_object", {"code": codes}, kind={"a": 1})
    (folder / "pickle.json").write_text(json.dumps({**manifest, "name": "pickle"}))
    (folder / "pickle.safetensors").write_bytes(b"\x80\x04\x95cos\nsystem\n")
    save_file({"w": codes.float()}, str(folder / "model.safetensors"))
    (folder / "model.json").write_text(json.dumps({"format": "vom-torchrl/opponent-model", "kind": "vae"}))
    model = {"format": "vom-torchrl/opponent-model", "kind": "vae", "task": "speaker_listener", "pool": "scripted",
             "z_dim": 4, "width": 16, "iicr_held_out": 0.5}
    for name, changes in (("model_zdim", {"z_dim": "four"}), ("model_negative", {"z_dim": -4}),
                          ("model_width", {"width": 10**12})):
        save_file({"w": codes.float()}, str(folder / f"{name}.safetensors"))
        (folder / f"{name}.json").write_text(json.dumps({**model, **changes}))


def _with_tiny_budgets(argv: list[str]) -> list[str]:
    """The case's command on tiny budgets, so that a bad input that is not refused fails fast
    rather than training for an hour; the case's own keys come last and win."""
    command, *rest = argv
    if command == "train" and "--config" not in rest:
        return [command, *TRAIN, "run_dir={tmp}/new", *rest]
    if command == "run":
        return [command, "speaker_listener", "--config", "{inputs}/tiny_run.yaml", "out={tmp}/pipe", *rest]
    if command == "pretrain-pool":
        return [command, *rest[:1], "total_frames=200", "num_envs=2", "frames_per_batch=100", "warmup_frames=100",
                *rest[1:], "--runs", "{tmp}/pools", "--pool-dir", "{tmp}/pooldir",
                *([] if "--seeds" in rest else ["--seeds", "0"])]
    return argv


def _fill(arg: str, places: dict[str, str]) -> str:
    for place, path in places.items():
        arg = arg.replace(place, path)
    return arg


def _snapshot(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` by content; the empty ``.lock`` a refused writer may leave is no
    content (the lock is the kernel's ``flock``, not the file)."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and p.name != ".lock"}


@pytest.mark.parametrize(("name", "argv", "message"), CASES, ids=[c[0] for c in CASES])
def test_bad_input(name: str, argv: list[str], message: str, finished_run: Path, tmp_path: Path,
                   monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)  # a default folder (runs/...) would be created here, and seen
    inputs, run = tmp_path / "inputs", tmp_path / "run"
    _inputs(inputs)
    shutil.copytree(finished_run, run)
    config = (run / "config.yaml").read_text().replace(str(finished_run), str(run))
    (run / "config.yaml").write_text(config)
    if name == "resume empty checkpoint":
        (run / "checkpoint.pt").write_bytes(b"")
    if name == "resume checkpoint with a flipped byte":
        data = bytearray((run / "checkpoint.pt").read_bytes())
        data[len(data) // 2] ^= 0x01
        (run / "checkpoint.pt").write_bytes(bytes(data))
    if name == "resume checkpoint cut short":
        data = (run / "checkpoint.pt").read_bytes()
        (run / "checkpoint.pt").write_bytes(data[: len(data) // 2])
    if name == "resume metrics cut short":
        lines = (run / "metrics.csv").read_text().splitlines(keepends=True)
        (run / "metrics.csv").write_text("".join(lines[: len(lines) // 2]))
    if name == "plot damaged config":
        (run / "config.yaml").write_text("task: [speaker\n")
    if name == "plot damaged metrics":
        (run / "metrics.csv").write_text("frames,metric,value\n100,eval/return_mean\n")
    if name == "resume damaged metrics":
        (run / "metrics.csv").write_text("frames,metric,value\nabc,eval/return_mean,1.0\n")
    if name == "damaged dataset manifest":
        (tmp_path / "pipe").mkdir()
        (tmp_path / "pipe" / "dataset.json").write_text("{not json")
        (tmp_path / "pipe" / "dataset.safetensors").write_bytes(b"")
    if name == "disk full":
        import vom_torchrl.io

        def full(path, write):
            raise OSError(errno.ENOSPC, "No space left on device", str(path))

        monkeypatch.setattr(vom_torchrl.io, "atomic_write", full)
    if name.startswith("without the "):  # an environment without that optional extra
        import importlib.util

        missing, find_spec = name.split()[2].rstrip(","), importlib.util.find_spec
        monkeypatch.setattr(importlib.util, "find_spec", lambda module, *a: None if module == missing
                            else find_spec(module, *a))
    before = _snapshot(tmp_path)
    places = {"{tmp}": str(tmp_path), "{run}": str(run), "{inputs}": str(inputs)}
    filled = [_fill(a, places) for a in _with_tiny_budgets(argv)]
    assert main(filled) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("vom: error: "), err
    assert len(err) <= len("vom: error: ") + MESSAGE_LIMIT + 1, f"{len(err)} characters: {err[:400]}"
    assert message in err, err
    assert _snapshot(tmp_path) == before, "a refused command changed files"


def cases_by_group() -> dict[str, int]:
    """How many cases each commented group of :data:`CASES` holds, in the order they are listed."""
    lines = Path(__file__).read_text().split("CASES: list")[1].split("\n]\n")[0].splitlines()
    groups: dict[str, int] = {}
    group = ""
    for line in lines:
        if line.startswith("    # "):
            group = line.removeprefix("    # ").strip()
        elif line.startswith('    ("'):
            groups[group] = groups.get(group, 0) + 1
    return groups


def outcome_table() -> str:
    """docs/testing.md's table of the bad inputs by group (a test holds the page equal to it)."""
    groups = cases_by_group()
    rows = [f"| {group} | {count} | {count} | 0 |" for group, count in groups.items()]
    total = sum(groups.values())
    header = (f"| inputs | cases | exit 2, one line of at most {MESSAGE_LIMIT} characters after `vom: error: `, "
              "nothing written | otherwise |")
    return "\n".join([header, "|---|---:|---:|---:|", *rows, f"| **all** | **{total}** | **{total}** | **0** |"])


def test_the_docs_count_the_cases_by_group() -> None:
    assert sum(cases_by_group().values()) == len(CASES)
    page = (Path(__file__).parents[2] / "docs" / "testing.md").read_text()
    assert outcome_table() in page, "docs/testing.md's bad-input table is stale:\n" + outcome_table()


def test_the_table_is_long_enough() -> None:
    assert len(CASES) >= 40 and len({c[0] for c in CASES}) == len(CASES)


def test_configs_in_the_table_are_the_schema_defaults() -> None:
    """The cases override TINY only; the fixture's run is the one the table's resume cases target."""
    from vom_torchrl.training.config import TrainConfig

    assert set(TINY) <= set(asdict(TrainConfig()))
