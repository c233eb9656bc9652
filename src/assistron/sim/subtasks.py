"""The sub-task registry: one definition per scene-recovery sub-task (paper Sec. 5.1).

A :class:`SubTask` holds everything the rest of Assistron needs to know about a sub-task: its
canonical prompt (the VLA's instruction), the simulated users' own wordings (held out from
training), the policy's training paraphrases, the object it manipulates, its success predicate,
the scripted expert's routine and the point the hand must reach (closed-loop evaluation).
The environment (success dict), the expert, voice prompt matching, simulated users, policy
training and evaluation all read it. Adding a sub-task is one :func:`register_subtask` call
(``docs/architecture.md``; ``tests/sim/test_subtasks.py`` adds a toy one). Object footprints
for scene sampling belong to the objects, in :data:`assistron.sim.scene.FOOTPRINT`.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from assistron.errors import ConfigError
from assistron.kinematics import top_down, up_by, wrap_half_turn, yaw_of_quat
from assistron.sim import scene as S
from assistron.sim import tasks as T

if TYPE_CHECKING:  # pragma: no cover
    from assistron.sim.expert import Expert, ExpertStep

Predicate = Callable[[Any, Any, T.TaskConfig], bool]
Routine = Callable[["Expert", str], "Iterator[ExpertStep]"]


@dataclass(frozen=True)
class SubTask:
    """One sub-task.

    ``predicate(model, data, cfg)``: success on the MuJoCo state (``cfg``: the thresholds of
    :class:`~assistron.sim.tasks.TaskConfig`). ``routine(expert, name)``: the
    scripted expert's steps (a generator; step the env between items). ``reach_point(model,
    data)``: where the hand must get to (the object, or the drawer handle), for the evaluator's
    approach-failure count. ``user_phrases``: what simulated users say (never trained on);
    ``train_phrases``: paraphrases the policy is trained with.
    """

    name: str
    prompt: str
    object: str
    predicate: Predicate
    routine: Routine
    reach_point: Callable[[Any, Any], np.ndarray]
    user_phrases: tuple[str, ...] = ()
    train_phrases: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not self.name or not self.prompt.strip():
            raise ValueError("a sub-task needs a name and a non-empty prompt")
        if not self.user_phrases:
            object.__setattr__(self, "user_phrases", (self.prompt,))


_REGISTRY: dict[str, SubTask] = {}


def register_subtask(subtask: SubTask) -> SubTask:
    """Add ``subtask`` (in the paper's order of registration); a clashing name raises."""
    if subtask.name in _REGISTRY and _REGISTRY[subtask.name] is not subtask:
        raise ValueError(f"a sub-task named {subtask.name!r} is already registered")
    _REGISTRY[subtask.name] = subtask
    return subtask


def unregister_subtask(name: str) -> None:
    """Remove a registered sub-task (tests and plugins)."""
    _REGISTRY.pop(name, None)


@contextlib.contextmanager
def registered(subtask: SubTask) -> Iterator[SubTask]:
    """Register ``subtask`` for the duration of a ``with`` block (tests)."""
    register_subtask(subtask)
    try:
        yield subtask
    finally:
        unregister_subtask(subtask.name)


def subtask_names() -> tuple[str, ...]:
    """Every registered sub-task, in order (the paper's five first)."""
    return tuple(_REGISTRY)


def get_subtask(name: str) -> SubTask:
    """The sub-task ``name``; an unknown name raises ValueError listing the known ones."""
    if name not in _REGISTRY:
        raise ConfigError(f"unknown sub-task {name!r}; choose from {', '.join(_REGISTRY)}")
    return _REGISTRY[name]


def check_names(names: Any, what: str = "sub-task") -> tuple[str, ...]:
    """``names`` as a tuple after checking each is registered (ValueError names the bad ones)."""
    names = tuple(names)
    bad = [n for n in names if n not in _REGISTRY]
    if bad:
        raise ConfigError(f"unknown {what}(s) {bad}; choose from {', '.join(_REGISTRY)}")
    return names


def prompts() -> dict[str, str]:
    """name -> canonical prompt, for prompt matching and the policy's instructions."""
    return {n: s.prompt for n, s in _REGISTRY.items()}


def by_prompt(prompt: str) -> SubTask | None:
    """The sub-task whose canonical prompt is ``prompt`` (None if none)."""
    return next((s for s in _REGISTRY.values() if s.prompt == prompt), None)


def evaluate(model: Any, data: Any, cfg: T.TaskConfig | None = None) -> dict[str, bool]:
    """Success of every registered sub-task on the current state."""
    cfg = cfg or T.TaskConfig()
    return {name: bool(s.predicate(model, data, cfg)) for name, s in _REGISTRY.items()}


def is_done(name: str, model: Any, data: Any, cfg: T.TaskConfig | None = None) -> bool:
    """Whether sub-task ``name`` holds on the current state."""
    return bool(get_subtask(name).predicate(model, data, cfg or T.TaskConfig()))


def partial_success(success: dict[str, bool]) -> float:
    """The paper's partial success: the share of sub-tasks done (0.2 each for five)."""
    return sum(bool(v) for v in success.values()) / max(1, len(success))


def _body_point(name: str) -> Callable[[Any, Any], np.ndarray]:
    def point(model: Any, data: Any) -> np.ndarray:
        return data.xpos[model.body(name).id].copy()

    return point


def _handle_point(model: Any, data: Any) -> np.ndarray:
    return data.site_xpos[model.site("handle").id].copy()


# --------------------------------------------------------------------------- expert routines
def open_drawer_routine(ex: Expert, subtask: str = "open_drawer", opening: float = 0.16):
    """Grasp the handle from above (fingers straddling the bar) and pull along the slide."""
    m, d, c = ex.env.model, ex.env.data, ex.cfg
    hid = m.site("handle").id
    rot = top_down(0.0)  # finger travel along world y, on either side of the vertical bar
    handle = d.site_xpos[hid].copy()
    ex.gripper = 0.0
    yield from ex.move(subtask, "approach", handle + up_by(c.hover), rot)
    ex.gripper = 0.0
    yield from ex.move(subtask, "descend", lambda: d.site_xpos[hid] + up_by(0.005), rot,
                       speed=c.slow_speed, tol=0.004)  # fmt: skip
    yield from ex.hold_gripper(subtask, "grasp", 1.0, rot)
    start = d.site_xpos[hid].copy()
    goal = start - np.array([opening - T.drawer_opening(m, d), 0.0, 0.0])
    yield from ex.move(subtask, "pull", goal, rot, speed=0.1, tol=0.008, timeout=150)
    yield from ex.hold_gripper(subtask, "release", 0.0, rot)
    p, _ = ex.ik.tcp()
    yield from ex.move(subtask, "retreat", p + np.array([-0.04, 0.0, 0.12]), rot)


def grape_in_drawer_routine(ex: Expert, subtask: str = "grape_in_drawer"):
    """Open the drawer if needed, pick the grape (a clear grasp yaw), drop it in the drawer."""
    m, d = ex.env.model, ex.env.data
    if T.drawer_opening(m, d) < 0.13:
        yield from open_drawer_routine(ex, subtask)
    # finger travel along x keeps the hand's width away from the (open) drawer's side wall;
    # turn it where that brings a fingertip onto a neighbouring object
    grape, _ = ex.pose("grape")
    cab = ex.pose("cabinet")[0]
    options = (math.pi / 2, math.pi / 3, 2 * math.pi / 3)
    if abs(grape[1] - cab[1]) > S.CAB_WIDTH / 2 + 0.15:  # hand width clear of the drawer
        options = (*options, 0.0)
    yaw = ex.clearest_yaw("grape", options)
    yield from ex.pick(subtask, "grape", yaw)
    front = d.xpos[m.body("drawer").id]
    cab = d.xpos[m.body("cabinet").id]
    exposed = (front[0] + S.DRAWER_WALL, cab[0] - S.CAB_DEPTH / 2)  # open part of the drawer
    target = np.array([0.5 * sum(exposed), cab[1], 0.0])
    yield from ex.place(subtask, target, top_down(ex.grasp_yaw), release_z=0.09)


def avocado_in_box_routine(ex: Expert, subtask: str = "avocado_in_box"):
    """Pick the avocado across its short axis and drop it in the box."""
    _, quat = ex.pose("avocado")
    yaw = wrap_half_turn(yaw_of_quat(quat))  # close across the short (body y) axis
    yield from ex.pick(subtask, "avocado", yaw)
    box = ex.pose("box")[0]
    yield from ex.place(subtask, box, top_down(ex.grasp_yaw), release_z=0.12)


def marker_in_red_cup_routine(ex: Expert, subtask: str = "marker_in_red_cup"):
    """Grasp the marker off-centre, turn it upright over the red cup, lower it in."""
    sc = ex.env.config.scene
    off = 0.035
    half = sc.marker_half_length + sc.marker_radius
    yield from ex.insert_upright(subtask, "marker", "red_cup", off, below=half + off,
                                 half_length=half)  # fmt: skip


def toothpaste_in_blue_cup_routine(ex: Expert, subtask: str = "toothpaste_in_blue_cup"):
    """Grasp the toothpaste off-centre, turn it upright over the blue cup, lower it in."""
    sc = ex.env.config.scene
    off = 0.04
    half = sc.toothpaste_half[0]
    yield from ex.insert_upright(subtask, "toothpaste", "blue_cup", off, below=half + off,
                                 half_length=half)  # fmt: skip


# --------------------------------------------------------------------------- the five sub-tasks
register_subtask(SubTask(
    name="open_drawer",
    prompt="open the drawer",
    object="drawer",
    predicate=T.open_drawer,
    routine=open_drawer_routine,
    reach_point=_handle_point,
    user_phrases=("open the drawer", "please pull the drawer open", "can you open the drawer",
                  "open up the drawer for me"),
    train_phrases=("pull out the drawer", "could you open the drawer", "slide the drawer open",
                   "open the cabinet drawer", "get the drawer open"),
))  # fmt: skip
register_subtask(SubTask(
    name="grape_in_drawer",
    prompt="put the grape in the drawer",
    object="grape",
    predicate=T.grape_in_drawer,
    routine=grape_in_drawer_routine,
    reach_point=_body_point("grape"),
    user_phrases=("put the grape in the drawer", "place the grape inside the drawer",
                  "move the grape into the drawer", "drop the grape in the drawer please"),
    train_phrases=("put the grape into the open drawer", "could you place the grape in the drawer",
                   "drop the grape into the drawer", "the grape goes in the drawer",
                   "pick the grape up and put it in the drawer"),
))  # fmt: skip
register_subtask(SubTask(
    name="avocado_in_box",
    prompt="put the avocado in the box",
    object="avocado",
    predicate=T.avocado_in_box,
    routine=avocado_in_box_routine,
    reach_point=_body_point("avocado"),
    user_phrases=("put the avocado in the box", "place the avocado into the box",
                  "move the avocado to the box", "pick up the avocado and put it in the box"),
    train_phrases=("put the avocado inside the box", "could you place the avocado in the box",
                   "drop the avocado into the box", "the avocado goes in the box",
                   "grab the avocado and put it in the box"),
))  # fmt: skip
register_subtask(SubTask(
    name="marker_in_red_cup",
    prompt="put the marker pen in the red cup",
    object="marker",
    predicate=T.marker_in_red_cup,
    routine=marker_in_red_cup_routine,
    reach_point=_body_point("marker"),
    user_phrases=("put the marker pen in the red cup", "insert the marker into the red cup",
                  "place the pen in the red cup", "put the marker in the red cup please"),
    train_phrases=("put the pen into the red cup", "could you place the marker in the red cup",
                   "stick the marker pen in the red cup", "the marker goes in the red cup"),
))  # fmt: skip
register_subtask(SubTask(
    name="toothpaste_in_blue_cup",
    prompt="put the toothpaste in the blue cup",
    object="toothpaste",
    predicate=T.toothpaste_in_blue_cup,
    routine=toothpaste_in_blue_cup_routine,
    reach_point=_body_point("toothpaste"),
    user_phrases=("put the toothpaste in the blue cup", "insert the toothpaste into the blue cup",
                  "place the toothpaste tube in the blue cup",
                  "put the toothpaste in the blue cup please"),
    train_phrases=("put the toothpaste tube into the blue cup",
                   "could you place the toothpaste in the blue cup",
                   "stick the toothpaste in the blue cup", "the toothpaste goes in the blue cup"),
))  # fmt: skip

PAPER_SUBTASKS: tuple[str, ...] = subtask_names()
"""The paper's five sub-tasks, in its order."""
