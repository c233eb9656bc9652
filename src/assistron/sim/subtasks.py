"""The sub-task registry: one definition per scene-recovery sub-task (paper Sec. 5.1).

A :class:`SubTask` holds everything the rest of Assistron needs to know about a sub-task: its
canonical prompt (the VLA's instruction), the simulated users' own wordings (held out from
training), the policy's training paraphrases, the object it manipulates, its success predicate,
the scripted expert's routine and the point the hand must reach (closed-loop evaluation; by
default its object's, :mod:`assistron.sim.objects`). The environment (success dict), the expert,
voice prompt matching, simulated users, policy training and evaluation all read it. Adding a
sub-task is one :func:`register_subtask` call, its predicate (:mod:`assistron.sim.tasks`) and
its routine (:mod:`assistron.sim.routines`); a new object is one more registered
:class:`~assistron.sim.objects.SceneObject` (``docs/architecture.md``, "Where to change what";
``tests/sim/test_subtasks.py`` adds a toy sub-task, ``tests/sim/test_objects.py`` a toy object
with its sub-task).
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from assistron.errors import ConfigError
from assistron.sim import objects, routines, tasks
from assistron.util.registry import Registry

Predicate = Callable[[Any, Any, tasks.TaskConfig], bool]
Routine = Callable[[routines.Primitives, str], routines.Steps]


@dataclass(frozen=True)
class SubTask:
    """One sub-task.

    ``predicate(model, data, cfg)``: success on the MuJoCo state (``cfg``: the thresholds of
    :class:`~assistron.sim.tasks.TaskConfig`). ``routine(expert, name)``: the
    scripted expert's steps (a generator; step the env between items;
    :mod:`assistron.sim.routines`). ``object``: the body it manipulates, a registered object
    or one of its parts (the cabinet's ``drawer``). ``reach_point(model, data)``: where the hand
    must get to, for the evaluator's approach-failure count (None: the object's own, e.g. the
    drawer handle). ``user_phrases``: what simulated users say (never trained on);
    ``train_phrases``: paraphrases the policy is trained with.
    """

    name: str
    prompt: str
    object: str
    predicate: Predicate
    routine: Routine
    reach_point: Callable[[Any, Any], np.ndarray] | None = None
    user_phrases: tuple[str, ...] = ()
    train_phrases: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not self.name or not self.prompt.strip():
            raise ValueError("a sub-task needs a name and a non-empty prompt")
        if not self.user_phrases:
            object.__setattr__(self, "user_phrases", (self.prompt,))
        if self.reach_point is None:
            object.__setattr__(self, "reach_point", functools.partial(_reach, self.object))


def _reach(body: str, model: Any, data: Any) -> np.ndarray:
    """Where a hand must get to for the object holding ``body`` (looked up when asked)."""
    return objects.owner(body).reach_point(model, data)


SUBTASKS: Registry[SubTask] = Registry("sub-task")
"""Every sub-task by name, in the paper's order of registration."""


def register_subtask(subtask: SubTask) -> SubTask:
    """Add ``subtask`` (in the paper's order of registration); a clashing name raises, and so
    does an object that no registered :class:`~assistron.sim.objects.SceneObject` is or holds."""
    if subtask.name in SUBTASKS and SUBTASKS.get(subtask.name) is not subtask:
        raise ValueError(f"a sub-task named {subtask.name!r} is already registered")
    objects.owner(subtask.object)
    return SUBTASKS.add(subtask.name, subtask, repr(subtask.prompt))


def unregister_subtask(name: str) -> None:
    """Remove a registered sub-task (tests and plugins)."""
    SUBTASKS.remove(name)


@contextlib.contextmanager
def registered(subtask: SubTask, *new_objects: objects.SceneObject) -> Iterator[SubTask]:
    """Register ``subtask`` (after the ``new_objects`` it needs, if any) for the duration of a
    ``with`` block (tests); all are unregistered after it. An object already registered as the
    very same spec is kept (and left registered); another spec under a taken name raises."""
    added: list[str] = []
    try:
        for obj in new_objects:
            known = obj.name in objects.object_names()
            objects.register_object(obj)
            if not known:
                added.append(obj.name)
        register_subtask(subtask)
        try:
            yield subtask
        finally:
            unregister_subtask(subtask.name)
    finally:
        for name in reversed(added):
            objects.unregister_object(name)


def subtask_names() -> tuple[str, ...]:
    """Every registered sub-task, in order (the paper's five first)."""
    return SUBTASKS.names()


def get_subtask(name: str) -> SubTask:
    """The sub-task ``name``; an unknown name raises ValueError listing the known ones."""
    return SUBTASKS.get(name)


def check_names(names: Any, what: str = "sub-task") -> tuple[str, ...]:
    """``names`` as a tuple after checking each is registered (ValueError names the bad ones)."""
    names = tuple(names)
    bad = [n for n in names if n not in SUBTASKS]
    if bad:
        raise ConfigError(f"unknown {what}(s) {bad}; choose from {', '.join(SUBTASKS.names())}")
    return names


def prompts() -> dict[str, str]:
    """name -> canonical prompt, for prompt matching and the policy's instructions."""
    return {n: s.prompt for n, s in SUBTASKS.items()}


def by_prompt(prompt: str) -> SubTask | None:
    """The sub-task whose canonical prompt is ``prompt`` (None if none)."""
    return next((s for _, s in SUBTASKS.items() if s.prompt == prompt), None)


def evaluate(model: Any, data: Any, cfg: tasks.TaskConfig | None = None) -> dict[str, bool]:
    """Success of every registered sub-task on the current state."""
    cfg = cfg or tasks.TaskConfig()
    return {name: bool(s.predicate(model, data, cfg)) for name, s in SUBTASKS.items()}


def is_done(name: str, model: Any, data: Any, cfg: tasks.TaskConfig | None = None) -> bool:
    """Whether sub-task ``name`` holds on the current state."""
    return bool(get_subtask(name).predicate(model, data, cfg or tasks.TaskConfig()))


def aim_point(name: str, body: str | None, model: Any, data: Any) -> np.ndarray:
    """Where the hand must get to for sub-task ``name`` while the work is on ``body`` (the
    drawer while a grape plan opens it): that body's reach point; the sub-task's own
    ``reach_point`` for its own object or None."""
    spec = get_subtask(name)
    if body is None or body == spec.object:
        return spec.reach_point(model, data)
    return objects.owner(body).reach_point(model, data)


def partial_success(success: dict[str, bool]) -> float:
    """The paper's partial success: the share of sub-tasks done (0.2 each for five)."""
    return sum(bool(v) for v in success.values()) / max(1, len(success))


# --------------------------------------------------------------------------- the five sub-tasks
register_subtask(
    SubTask(
        "open_drawer",
        "open the drawer",
        "drawer",
        tasks.open_drawer,
        routines.open_drawer_routine,
        user_phrases=(
            "open the drawer",
            "please pull the drawer open",
            "can you open the drawer",
            "open up the drawer for me",
        ),
        train_phrases=(
            "pull out the drawer",
            "could you open the drawer",
            "slide the drawer open",
            "open the cabinet drawer",
            "get the drawer open",
        ),
    )
)
register_subtask(
    SubTask(
        "grape_in_drawer",
        "put the grape in the drawer",
        "grape",
        tasks.grape_in_drawer,
        routines.grape_in_drawer_routine,
        user_phrases=(
            "put the grape in the drawer",
            "place the grape inside the drawer",
            "move the grape into the drawer",
            "drop the grape in the drawer please",
        ),
        train_phrases=(
            "put the grape into the open drawer",
            "could you place the grape in the drawer",
            "drop the grape into the drawer",
            "the grape goes in the drawer",
            "pick the grape up and put it in the drawer",
        ),
    )
)
register_subtask(
    SubTask(
        "avocado_in_box",
        "put the avocado in the box",
        "avocado",
        tasks.avocado_in_box,
        routines.avocado_in_box_routine,
        user_phrases=(
            "put the avocado in the box",
            "place the avocado into the box",
            "move the avocado to the box",
            "pick up the avocado and put it in the box",
        ),
        train_phrases=(
            "put the avocado inside the box",
            "could you place the avocado in the box",
            "drop the avocado into the box",
            "the avocado goes in the box",
            "grab the avocado and put it in the box",
        ),
    )
)
register_subtask(
    SubTask(
        "marker_in_red_cup",
        "put the marker pen in the red cup",
        "marker",
        tasks.marker_in_red_cup,
        routines.marker_in_red_cup_routine,
        user_phrases=(
            "put the marker pen in the red cup",
            "insert the marker into the red cup",
            "place the pen in the red cup",
            "put the marker in the red cup please",
        ),
        train_phrases=(
            "put the pen into the red cup",
            "could you place the marker in the red cup",
            "stick the marker pen in the red cup",
            "the marker goes in the red cup",
        ),
    )
)
register_subtask(
    SubTask(
        "toothpaste_in_blue_cup",
        "put the toothpaste in the blue cup",
        "toothpaste",
        tasks.toothpaste_in_blue_cup,
        routines.toothpaste_in_blue_cup_routine,
        user_phrases=(
            "put the toothpaste in the blue cup",
            "insert the toothpaste into the blue cup",
            "place the toothpaste tube in the blue cup",
            "put the toothpaste in the blue cup please",
        ),
        train_phrases=(
            "put the toothpaste tube into the blue cup",
            "could you place the toothpaste in the blue cup",
            "stick the toothpaste in the blue cup",
            "the toothpaste goes in the blue cup",
        ),
    )
)

PAPER_SUBTASKS: tuple[str, ...] = subtask_names()
"""The paper's five sub-tasks, in its order."""
