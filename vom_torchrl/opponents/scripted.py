"""Scripted opponent behaviours, one family per task, each member a different parameter value.

A member is never code stored in a file: a pool names its *kind* (a function defined here or in
:mod:`vom_torchrl.opponents.mlp`) and stores only tensors, so loading a pool executes nothing.

Every kind acts on a whole batch of sub-environments at once: ``obs`` is ``[*B, n_opp, obs_dim]``
and the parameters come already gathered per sub-environment (``[*B, ...]``), so sub-environments
that hold different members are handled in one vectorised call.
"""

from __future__ import annotations

import itertools
import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from vom_torchrl.opponents.control import move_towards
from vom_torchrl.tasks import THESIS_SYMBOLS, TaskSpec

Params = dict[str, torch.Tensor]
ActFn = Callable[[torch.Tensor, Params], torch.Tensor]

POOL_SIZE = 5
N_COLOURS = 3


def cyclic_codes(n_members: int = POOL_SIZE, n_symbols: int = THESIS_SYMBOLS) -> torch.Tensor:
    """Member ``m`` sends symbol ``(colour + m) mod n_symbols``: for any colour, all members disagree.

    With five members over five symbols every symbol is used by three members for three different
    colours, so a symbol alone says nothing about the goal; so it is with three members over three.
    """
    colours = torch.arange(N_COLOURS)
    return torch.stack([(colours + m) % n_symbols for m in range(n_members)])


#: Five codes (rows: member; columns: red, green, blue) that overlap as the thesis's speakers do
#: (section 5.3.1: "many agents generate the same communication message when they observe the same
#: color"): for every colour three members send the same symbol, every code is injective (a listener
#: told the speaker can always decode it), and no two codes are equal, so members agree on at most two
#: colours of three. Symbol 0, say, means red to members 0-2 and green to member 3: a listener that
#: does not know the speaker is misled a quarter of the time it hears it.
OVERLAPPING_CODES = ((0, 1, 2), (0, 1, 3), (0, 2, 1), (1, 0, 2), (3, 1, 2))


#: A speaker none of the shipped pools holds (``pool: unseen``), to play agents against one they never
#: met: it overlaps the thesis's speakers as they overlap each other (red -> 0 as members 0-2 say,
#: green -> 2 as member 2, blue -> 3 as member 1) yet equals none of them, nor any cyclic code.
UNSEEN_CODE = (0, 2, 3)


#: The size of the ``many`` pools (issue: pools of 20), against the five of the thesis's.
MANY = 20


def many_codes(n_members: int = MANY) -> torch.Tensor:
    """``n_members`` injective codes over the five symbols (``pool: many``): the thesis's five
    overlapping codes first, then, one at a time, the code that keeps each (colour, symbol) pair's
    use most even (ties broken in lexicographic order), never :data:`UNSEEN_CODE`. At twenty members
    each symbol means each colour to three to five of them, so a symbol alone says little of the
    goal and knowing the speaker is worth the more."""
    chosen: list[tuple[int, ...]] = list(OVERLAPPING_CODES)
    left = [c for c in itertools.permutations(range(THESIS_SYMBOLS), N_COLOURS)
            if c not in chosen and c != UNSEEN_CODE]

    def spread(codes: list[tuple[int, ...]]) -> tuple[int, int]:
        uses = Counter((colour, symbol) for code in codes for colour, symbol in enumerate(code))
        return max(uses.values()), sum(n * n for n in uses.values())

    while len(chosen) < n_members:
        best = min(left, key=lambda c: (spread([*chosen, c]), c))
        chosen.append(best)
        left.remove(best)
    return torch.tensor(chosen)


def overlapping_codes() -> torch.Tensor:
    """:data:`OVERLAPPING_CODES` as a ``[5, 3]`` tensor: the thesis's speaker pool."""
    return torch.tensor(OVERLAPPING_CODES)


def decoders(codes: torch.Tensor) -> torch.Tensor:
    """Inverse of each code: symbol -> colour (landmark) index, -1 for symbols a code never uses."""
    decode = torch.full((codes.shape[0], THESIS_SYMBOLS), -1, dtype=torch.long, device=codes.device)
    decode.scatter_(1, codes, torch.arange(N_COLOURS, device=codes.device).expand_as(codes).contiguous())
    return decode


# ----------------------------------------------------------------------------- speaker-listener
def speak_code(colour: torch.Tensor, code: torch.Tensor) -> torch.Tensor:
    """One-hot symbol ``[*B, n, 5]`` that ``code`` ``[*B, 3]`` assigns to each agent's colour ``[*B, n, 3]``."""
    index = colour.argmax(-1)
    symbol = code.unsqueeze(-2).expand(*index.shape, N_COLOURS).gather(-1, index[..., None]).squeeze(-1)
    return F.one_hot(symbol, THESIS_SYMBOLS).to(colour.dtype)


def speaker_code(obs: torch.Tensor, params: Params) -> torch.Tensor:
    """The speaker sees the goal colour (3) and says the symbol its code assigns to it."""
    return speak_code(obs, params["code"])


# ----------------------------------------------------------------------- double speaker-listener
# agent_1's observation: vel 0:2, landmarks (relative) 2:8, learner's goal colour 8:11, comm 11:16
def partner_code(obs: torch.Tensor, params: Params) -> torch.Tensor:
    """Says the learner's goal colour in its own code; moves where the learner's symbol points.

    The partner reads the learner's symbol with the inverse of its own code. Until it hears a symbol
    that its code uses, it waits at the centroid of the landmarks, the best guess without a message.
    """
    vel, landmarks = obs[..., 0:2], obs[..., 2:8].unflatten(-1, (N_COLOURS, 2))
    heard = obs[..., 11:16]
    decode = params["decode"].unsqueeze(-2).expand(*heard.shape[:-1], THESIS_SYMBOLS)
    target = decode.gather(-1, heard.argmax(-1, keepdim=True)).squeeze(-1)
    understood = (heard.sum(-1) > 0.5) & (target >= 0)
    goal = landmarks.gather(-2, target.clamp(min=0)[..., None, None].expand(*target.shape, 1, 2))
    rel = torch.where(understood[..., None], goal.squeeze(-2), landmarks.mean(-2))
    return torch.cat([move_towards(rel, vel), speak_code(obs[..., 8:11], params["code"])], -1)


# --------------------------------------------------------------------------------- predator-prey
# predator observation: vel 0:2, pos 2:4, obstacles (relative) 4:8, other predators 8:12,
# prey (relative) 12:14, prey velocity 14:16
PURSUIT_STRATEGIES = ("chase", "intercept", "surround", "herd", "zone")


def pursuit_targets(obs: torch.Tensor) -> torch.Tensor:
    """Relative targets ``[len(PURSUIT_STRATEGIES), *B, 3, 2]`` of every strategy for every predator."""
    pos, obstacles = obs[..., 2:4], obs[..., 4:8].unflatten(-1, (2, 2))
    prey, prey_vel = obs[..., 12:14], obs[..., 14:16]
    n_pred = obs.shape[-2]
    angle = torch.arange(n_pred, dtype=obs.dtype, device=obs.device) * (2 * math.pi / n_pred)
    ring = 0.25 * torch.stack([angle.cos(), angle.sin()], -1)  # [3, 2]
    first = torch.zeros(n_pred, 1, dtype=torch.bool, device=obs.device)
    first[0] = True
    prey_abs = pos + prey
    # herd: predator 0 chases, the others cut the prey off from the centre of the arena
    herd = torch.where(first, prey, 0.5 * prey_abs - pos)
    # zone: each predator guards a post (origin, then each obstacle) and leaves it for a close prey
    posts = torch.stack([-pos[..., 0, :], obstacles[..., 1, 0, :], obstacles[..., 2, 1, :]], -2)
    zone = torch.where(prey.norm(dim=-1, keepdim=True) < 0.6, prey, posts)
    return torch.stack([prey, prey + 0.5 * prey_vel, prey + ring, herd, zone])


def pursuit(obs: torch.Tensor, params: Params) -> torch.Tensor:
    """Each member is one pursuit strategy of :data:`PURSUIT_STRATEGIES`, shared by its 3 predators."""
    targets = pursuit_targets(obs)  # [K, *B, 3, 2]
    pick = params["strategy"][None, ..., None, None].expand(1, *targets.shape[1:])
    return move_towards(targets.gather(0, pick).squeeze(0), obs[..., 0:2])


# ----------------------------------------------------------------------------------------- spread
# observation: vel 0:2, pos 2:4, landmarks (relative) 4:10, learner (relative) 10:12,
# the other opponent (relative) 12:14, comm 14:18 (silent agents: zeros)
ASSIGNMENT_RULES = ("by_index", "by_index_rotated", "greedy_nearest", "left_to_right", "leave_learner_nearest")


def _assignments(me: torch.Tensor, mate: torch.Tensor, learner: torch.Tensor, lm: torch.Tensor,
                 first: torch.Tensor) -> torch.Tensor:
    """Landmark index ``[K, *B]`` that each rule gives this agent; ``first`` says it is agent_1.

    Every input is absolute and recovered from the agent's own observation, so both team members
    compute the same assignment without talking.
    """
    a1 = torch.where(first[..., None], me, mate)
    a2 = torch.where(first[..., None], mate, me)
    d1 = (lm - a1[..., None, :]).norm(dim=-1)  # [*B, 3]
    d2 = (lm - a2[..., None, :]).norm(dim=-1)
    shape = first.shape

    def pick(l1: torch.Tensor, l2: torch.Tensor) -> torch.Tensor:
        return torch.where(first, l1, l2)

    device = first.device
    by_index = pick(torch.full(shape, 1, device=device), torch.full(shape, 2, device=device))
    rotated = pick(torch.full(shape, 2, device=device), torch.full(shape, 0, device=device))
    g1 = d1.argmin(-1)
    g2 = d2.scatter(-1, g1[..., None], math.inf).argmin(-1)
    order = lm[..., 0].argsort(-1)
    left_right = pick(order[..., 0], order[..., 2])
    # leave the learner its nearest landmark; split the other two to minimise the team's distance
    skip = (lm - learner[..., None, :]).norm(dim=-1).argmin(-1, keepdim=True)
    three = torch.arange(3, device=device)
    rest = three.expand(*shape, 3)[(three != skip)].view(*shape, 2)
    r0, r1 = rest[..., 0], rest[..., 1]
    keep = (d1.gather(-1, r0[..., None]) + d2.gather(-1, r1[..., None])
            <= d1.gather(-1, r1[..., None]) + d2.gather(-1, r0[..., None]))
    keep = keep.squeeze(-1)
    leave = pick(torch.where(keep, r0, r1), torch.where(keep, r1, r0))
    return torch.stack([by_index, rotated, pick(g1, g2), left_right, leave])


def _absolute_positions(obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """An opponent's own position ``[*B, 2]``, the landmarks ``[*B, 3, 2]``, the learner's and the
    mate's positions ``[*B, 2]``, absolute, from its spread observation ``[*B, 18]``."""
    pos = obs[..., 2:4]
    return pos, pos[..., None, :] + obs[..., 4:10].unflatten(-1, (3, 2)), pos + obs[..., 10:12], pos + obs[..., 12:14]


def assigned_landmarks(obs: torch.Tensor) -> torch.Tensor:
    """The landmark index ``[K, *B, 2]`` that each rule of :data:`ASSIGNMENT_RULES` gives each of the
    two opponents, from their observations ``[*B, 2, 18]`` (agent_1 first)."""
    pos, lm, learner, mate = _absolute_positions(obs)
    first = torch.zeros(obs.shape[:-1], dtype=torch.bool, device=obs.device)
    first[..., 0] = True
    return _assignments(pos, mate, learner, lm, first)


def team_landmarks(obs: torch.Tensor) -> torch.Tensor:
    """The landmark index ``[K, *B, 2]`` that each rule gives agent_1 and agent_2, both read from
    agent_1's observation ``[*B, 18]``. One view gives every rule two distinct landmarks; the two
    agents' own views differ by rounding, and at a near tie (two landmarks equally near the learner)
    they can send both agents to one landmark, which :func:`assigned_landmarks` allows a scripted
    team but a shaped reward's "the landmark left over" cannot."""
    pos, lm, learner, mate = _absolute_positions(obs)
    both = (*obs.shape[:-1], 2)
    first = torch.zeros(both, dtype=torch.bool, device=obs.device)
    first[..., 0] = True
    return _assignments(torch.stack([pos, mate], -2), torch.stack([mate, pos], -2),
                        learner[..., None, :].expand(*both, 2), lm[..., None, :, :].expand(*both, 3, 2), first)


def assignment(obs: torch.Tensor, params: Params) -> torch.Tensor:
    """Each member is one landmark-assignment rule of :data:`ASSIGNMENT_RULES`."""
    choice = assigned_landmarks(obs)  # [K, *B, n_opp]
    chosen = choice.gather(0, params["rule"][None, ..., None].expand(1, *choice.shape[1:])).squeeze(0)
    pos, lm, _, _ = _absolute_positions(obs)
    goal = lm.gather(-2, chosen[..., None, None].expand(*chosen.shape, 1, 2)).squeeze(-2)
    return move_towards(goal - pos, obs[..., 0:2])


# --------------------------------------------------------------------------------------- registry
@dataclass(frozen=True)
class ScriptedFamily:
    """The scripted pool of one task: its policy kind and one parameter set and description per member."""

    task: str
    kind: str
    params: Params
    descriptions: tuple[str, ...]


def scripted_families(task: TaskSpec) -> dict[str, ScriptedFamily]:
    """Every scripted pool of a task, by pool name: ``scripted`` (five members) and smaller ones."""
    name = task.name
    families = {"scripted": _five_members(name)}
    if name == "speaker_listener":
        families["overlapping"] = ScriptedFamily(name, "speaker_code", {"code": overlapping_codes()}, tuple(
            f"speaker with the overlapping code (red, green, blue) -> {code}" for code in OVERLAPPING_CODES))
        families["unseen"] = ScriptedFamily(name, "speaker_code", {"code": torch.tensor([UNSEEN_CODE])}, (
            f"speaker never met in training: code (red, green, blue) -> {UNSEEN_CODE}",))
        families["many"] = ScriptedFamily(name, "speaker_code", {"code": many_codes()}, tuple(
            f"speaker {m} of {MANY}, code (red, green, blue) -> {tuple(code)}"
            for m, code in enumerate(many_codes().tolist())))
        # the quick start's problem: three codes to learn, and still no symbol that gives the goal away
        families["cyclic3"] = ScriptedFamily(name, "speaker_code", {"code": cyclic_codes(3, N_COLOURS)}, tuple(
            f"speaker with code colour c -> symbol (c + {m}) mod 3" for m in range(3)))
    return families


def _five_members(name: str) -> ScriptedFamily:
    codes = cyclic_codes()
    if name == "speaker_listener":
        return ScriptedFamily(name, "speaker_code", {"code": codes}, tuple(
            f"speaker with code colour c -> symbol (c + {m}) mod 5" for m in range(POOL_SIZE)))
    if name == "double_speaker_listener":
        return ScriptedFamily(name, "partner_code", {"code": codes, "decode": decoders(codes)}, tuple(
            f"partner that speaks and listens with code c -> (c + {m}) mod 5 and heads for the decoded landmark"
            for m in range(POOL_SIZE)))
    if name == "predator_prey":
        return ScriptedFamily(name, "pursuit", {"strategy": torch.arange(POOL_SIZE)}, tuple(
            f"predator team with pursuit strategy {s!r}" for s in PURSUIT_STRATEGIES))
    return ScriptedFamily(name, "assignment", {"rule": torch.arange(POOL_SIZE)}, tuple(
        f"spread team with landmark-assignment rule {r!r}" for r in ASSIGNMENT_RULES))


SCRIPTED_KINDS: dict[str, ActFn] = {
    "speaker_code": speaker_code,
    "partner_code": partner_code,
    "pursuit": pursuit,
    "assignment": assignment,
}
