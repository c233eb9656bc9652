"""The task vocabulary: each task's words, readable by every layer (voice matching, simulated
users, policy training, the simulator) without importing the simulator.

A :class:`TaskWords` is a task's canonical prompt (the VLA's instruction), what people say
(``user_phrases``, held out from training) and the policy's training paraphrases. The five
scene-recovery sub-tasks' words are registered here (paper Sec. 5.1); a sub-task registered
in :mod:`assistron.sim.subtasks` registers its words too, so a new one is known to voice at once.
"""

from __future__ import annotations

from dataclasses import dataclass

from assistron.util.registry import Registry

__all__ = ["VOCABULARY", "TaskWords", "prompts", "register_words", "words"]


@dataclass(frozen=True)
class TaskWords:
    """``name``: the task's key; ``prompt``: its canonical instruction; ``user_phrases``: what
    people say (default: the prompt); ``train_phrases``: paraphrases a policy is trained on."""

    name: str
    prompt: str
    user_phrases: tuple[str, ...] = ()
    train_phrases: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not self.name or not self.prompt.strip():
            raise ValueError("a task needs a name and a non-empty prompt")
        if not self.user_phrases:
            object.__setattr__(self, "user_phrases", (self.prompt,))


VOCABULARY: Registry[TaskWords] = Registry("task")
"""Every task's words by name, in registration order (the paper's five first)."""


def register_words(entry: TaskWords) -> TaskWords:
    """Make ``entry`` known (the same words again are a no-op; other words under a taken name
    are refused)."""
    return VOCABULARY.add(entry.name, entry, repr(entry.prompt))


def words(name: str) -> TaskWords:
    """The words of task ``name`` (a ConfigError lists the known tasks)."""
    return VOCABULARY.get(name)


def prompts() -> dict[str, str]:
    """name -> canonical prompt of every registered task."""
    return {name: w.prompt for name, w in VOCABULARY.items()}


# ------------------------------------------------------ the five scene-recovery sub-tasks' words
register_words(
    TaskWords(
        "open_drawer",
        "open the drawer",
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
register_words(
    TaskWords(
        "grape_in_drawer",
        "put the grape in the drawer",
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
register_words(
    TaskWords(
        "avocado_in_box",
        "put the avocado in the box",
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
register_words(
    TaskWords(
        "marker_in_red_cup",
        "put the marker pen in the red cup",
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
register_words(
    TaskWords(
        "toothpaste_in_blue_cup",
        "put the toothpaste in the blue cup",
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
