"""The sub-task registry: one definition per scene-recovery sub-task (paper Sec. 5.1).

A :class:`SubTask` holds everything the rest of Assistron needs to know about a sub-task: its
words (canonical prompt, users' wordings, training paraphrases; :mod:`assistron.core.vocabulary`,
which voice reads without the simulator), the object it manipulates, its success predicate, the
scripted expert's routine and the point the hand must reach (by default its object's). The
environment, the expert, simulated users, policy training and evaluation read it. A new
sub-task is one file: a :func:`register_subtask` call with its predicate and routine (its words
are registered with it; ``tests/sim/test_subtasks.py`` adds a toy one, ``tests/sim/test_objects.py``
a toy object with its sub-task); ``docs/architecture.md``, "Where to change what".
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from assistron.core.vocabulary import VOCABULARY, TaskWords, register_words, words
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

    @classmethod
    def of(
        cls,
        words: TaskWords,
        body: str,
        predicate: Predicate,
        routine: Routine,
        reach_point: Callable[[Any, Any], np.ndarray] | None = None,
    ) -> SubTask:
        """The sub-task with ``words`` (:mod:`assistron.core.vocabulary`) on ``body``."""
        return cls(
            words.name,
            words.prompt,
            body,
            predicate,
            routine,
            reach_point,
            words.user_phrases,
            words.train_phrases,
        )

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
_OWN_WORDS: set[str] = set()  # tasks whose words a register_subtask call brought


def register_subtask(subtask: SubTask) -> SubTask:
    """Add ``subtask`` (in the paper's order of registration); a clashing name raises, and so
    does an object that no registered :class:`~assistron.sim.objects.SceneObject` is or holds."""
    if subtask.name in SUBTASKS and SUBTASKS.get(subtask.name) is not subtask:
        raise ValueError(f"a sub-task named {subtask.name!r} is already registered")
    objects.owner(subtask.object)
    new_words = subtask.name not in VOCABULARY
    register_words(
        TaskWords(subtask.name, subtask.prompt, subtask.user_phrases, subtask.train_phrases)
    )
    if new_words:
        _OWN_WORDS.add(subtask.name)
    return SUBTASKS.add(subtask.name, subtask, repr(subtask.prompt))


def unregister_subtask(name: str) -> None:
    """Remove a registered sub-task (tests and plugins)."""
    SUBTASKS.remove(name)
    if name in _OWN_WORDS:  # words it brought with it go with it
        VOCABULARY.remove(name)
        _OWN_WORDS.discard(name)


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
# (their words: assistron.core.vocabulary; predicates: sim.tasks; routines: sim.routines)
register_subtask(
    SubTask.of(words("open_drawer"), "drawer", tasks.open_drawer, routines.open_drawer_routine)
)
register_subtask(
    SubTask.of(
        words("grape_in_drawer"), "grape", tasks.grape_in_drawer, routines.grape_in_drawer_routine
    )
)
register_subtask(
    SubTask.of(
        words("avocado_in_box"), "avocado", tasks.avocado_in_box, routines.avocado_in_box_routine
    )
)
register_subtask(
    SubTask.of(
        words("marker_in_red_cup"),
        "marker",
        tasks.marker_in_red_cup,
        routines.marker_in_red_cup_routine,
    )
)
register_subtask(
    SubTask.of(
        words("toothpaste_in_blue_cup"),
        "toothpaste",
        tasks.toothpaste_in_blue_cup,
        routines.toothpaste_in_blue_cup_routine,
    )
)

PAPER_SUBTASKS: tuple[str, ...] = subtask_names()
"""The paper's five sub-tasks, in its order."""
