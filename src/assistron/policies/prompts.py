"""Instruction paraphrases used to augment training prompts (language robustness).

Keys are the canonical prompts of :data:`assistron.sim.tasks.PROMPTS`. These wordings are
deliberately different from the simulated users' own (:mod:`assistron.users.simulated`), which
stay held out for evaluation (``assistron policy eval --paraphrases``).
"""

from __future__ import annotations

TRAIN_PARAPHRASES: dict[str, tuple[str, ...]] = {
    "open the drawer": (
        "pull out the drawer",
        "could you open the drawer",
        "slide the drawer open",
        "open the cabinet drawer",
        "get the drawer open",
    ),
    "put the grape in the drawer": (
        "put the grape into the open drawer",
        "could you place the grape in the drawer",
        "drop the grape into the drawer",
        "the grape goes in the drawer",
        "pick the grape up and put it in the drawer",
    ),
    "put the avocado in the box": (
        "put the avocado inside the box",
        "could you place the avocado in the box",
        "drop the avocado into the box",
        "the avocado goes in the box",
        "grab the avocado and put it in the box",
    ),
    "put the marker pen in the red cup": (
        "put the pen into the red cup",
        "could you place the marker in the red cup",
        "stick the marker pen in the red cup",
        "the marker goes in the red cup",
    ),
    "put the toothpaste in the blue cup": (
        "put the toothpaste tube into the blue cup",
        "could you place the toothpaste in the blue cup",
        "stick the toothpaste in the blue cup",
        "the toothpaste goes in the blue cup",
    ),
}


def prompt_variants(
    task: str, paraphrases: dict[str, tuple[str, ...]] | None = None
) -> tuple[str, ...]:
    """``task`` followed by its training paraphrases (just ``task`` when it has none)."""
    table = TRAIN_PARAPHRASES if paraphrases is None else paraphrases
    return (task, *table.get(task, ()))
