"""Ways to fuse the user's command with the VLA's chunk (paper Sec. 5.2), one file each: the
blending's math as a pure function beside its :class:`Blender` class (``posterior`` uses the
math core's :mod:`assistron.core.guidance`, the paper's Eq. guidance3).

``make_blender(name, **params)`` builds a registered :class:`Blender`; ``BLENDERS`` lists them;
the experiments, the figures (each class's ``color``) and the server read the registry. Adding
one is a new module with a class decorated by :func:`register_blender` and an import line below
(``docs/architecture.md``, "Where to change what"; ``tests/control/blenders`` adds one).
"""

# Registration happens at import: one line per built-in blender.
from assistron.control.blenders import diffusion, direct, linear, posterior  # noqa: F401
from assistron.control.blenders.base import (
    BLENDERS,
    Blender,
    Guide,
    blender_names,
    get_blender,
    loop_guide,
    make_blender,
    register_blender,
)

__all__ = [
    "BLENDERS",
    "Blender",
    "Guide",
    "blender_names",
    "get_blender",
    "loop_guide",
    "make_blender",
    "register_blender",
]
