"""The control methods an experiment compares, as descriptors (paper Sec. 5.1 and 5.2).

A :class:`Method` says what a method needs (policy, detector, voice), who may drive (the user's
joystick, the VLA, both under Algorithm 1) and how it is named: ``name`` is the one spelling
accepted everywhere (CLI flags, result files, survey CSVs; case-insensitive, and the display
label is accepted too), ``label`` is what tables and figures show.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from assistron.util.registry import Registry

Drive = Literal["never", "always", "when_needed"]


@dataclass(frozen=True)
class Method:
    """One method.

    ``arbitrated``: Algorithm 1 decides AUTO / ASSIST (else the user's command goes straight to
    the robot). ``assist_only``: the robot moves only while the user commands (blending
    ablation; the blender picks the fusion). ``vla_gripper``: the VLA actuates the gripper
    (the voice-only baseline) instead of only signalling its intent. ``user_drives``: when a
    simulated user takes the stick: never (voice only), always, or when the robot needs it.
    ``voice``: the user speaks prompts. ``detector``: the interaction detector is used.
    """

    name: str
    label: str
    arbitrated: bool
    detector: bool
    voice: bool
    user_drives: Drive
    assist_only: bool = False
    vla_gripper: bool = False
    joystick: bool = True

    def needs_policy(self, blender_uses_policy: bool = True) -> bool:
        """Whether a VLA must be loaded (the assist-only Direct blending needs none)."""
        if not self.arbitrated:
            return False
        return blender_uses_policy or not self.assist_only


METHODS: Registry[Method] = Registry("method")
"""Every method by name (``--method``, the experiments' ``--methods``)."""


def register_method(method: Method) -> Method:
    """Add ``method`` to :data:`METHODS` (names are unique, lower case)."""
    if method.name != method.name.lower() or not method.name:
        raise ValueError(f"method names are lower case and non-empty; got {method.name!r}")
    return METHODS.add(method.name, method, method.label)


DIRECT = register_method(
    Method(
        "direct",
        "Direct joystick",
        arbitrated=False,
        detector=False,
        voice=False,
        user_drives="always",
    )
)
VLA = register_method(
    Method(
        "vla",
        "VLA",
        arbitrated=True,
        detector=False,
        voice=True,
        user_drives="never",
        vla_gripper=True,
        joystick=False,
    )
)
ASSISTRON = register_method(
    Method(
        "assistron",
        "Assistron",
        arbitrated=True,
        detector=True,
        voice=True,
        user_drives="when_needed",
    )
)
ASSIST_ONLY = register_method(
    Method(
        "assist_only",
        "Assist only",
        arbitrated=True,
        detector=False,
        voice=False,
        user_drives="always",
        assist_only=True,
    )
)

SCENE_METHODS: tuple[str, ...] = ("direct", "vla", "assistron")
"""The scene-recovery comparison of Sec. 5.1, in the paper's order."""


def get_method(name: str | Method) -> Method:
    """The method called ``name`` (its name or its label, any case); else ValueError naming the
    accepted spellings."""
    if isinstance(name, Method):
        return name
    key = str(name).strip().lower()
    for _, m in METHODS.items():
        if key in (m.name, m.label.lower()):
            return m
    raise METHODS.unknown(name)


def method_names(methods: tuple[str, ...] | None = None) -> tuple[str, ...]:
    """Canonical names of ``methods`` (default: every registered method)."""
    return tuple(get_method(m).name for m in (methods or METHODS.names()))
