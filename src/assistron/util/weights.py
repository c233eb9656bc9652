"""Reading torch files without ever running code from them (one home for checkpoints and
detector weights).

``torch.load(weights_only=True)`` unpickles only tensors and plain containers; on top of it a
zip container is checked entry by entry (stored, CRC32 right) so a flipped bit is an error, not
a silently different weight, and a file that holds pickled Python objects is refused with the
names of the objects it would import (read with :mod:`pickletools`, which executes nothing).
"""

from __future__ import annotations

import io
import pickletools
import re
import zipfile
from pathlib import Path
from typing import Any

import torch

from assistron.errors import ConfigError

_UNSUPPORTED_GLOBAL = re.compile(r"GLOBAL ([\w.]+)")


def read_torch_file(path: Path, fix: str, what: str = "checkpoint") -> Any:
    """``torch.load(path, weights_only=True)`` on CPU; every failure is a :class:`ConfigError`.

    Zip-format files (``torch.save``'s format) are first checked entry by entry: stored, not
    compressed (``torch.save`` never compresses), and each CRC32 right. ``fix`` ends the
    messages (what to do about a bad file); ``what`` names the file in them.
    """
    problem = _zip_problem(path)
    if problem is not None:
        raise ConfigError(f"{path} is not a readable {what} (corrupt: {problem}); {fix}")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        found = _UNSUPPORTED_GLOBAL.search(str(exc))
        objects = [found.group(1)] if found else _pickled_globals(path)
        if objects:
            raise ConfigError(
                f"{path} holds pickled Python objects ({', '.join(objects[:3])}), not only "
                "tensors: "
                "refused, since loading it could run code from the file (assistron loads "
                "checkpoints with weights_only=True and never runs code from a file; do not "
                f"load it with weights_only=False unless you trust its source); {fix}"
            ) from exc
        raise ConfigError(
            f"{path} is not a readable {what} (corrupt or truncated: {type(exc).__name__}); {fix}"
        ) from exc


def _pickled_globals(path: Path) -> list[str]:
    """Names of the Python callables/classes a torch or pickle file would import (read with
    :mod:`pickletools`, which never executes anything); torch's and ``collections``' are left
    out. Best effort: ``[]`` when the file cannot be scanned."""
    found: list[str] = []
    try:
        if zipfile.is_zipfile(path):
            with zipfile.ZipFile(path) as z:
                names = [n for n in z.namelist() if n.endswith("data.pkl")]
                stream = io.BytesIO(z.read(names[0]) if names else b"")
        else:
            with path.open("rb") as fh:
                stream = io.BytesIO(fh.read(1 << 24))
        for _ in range(4):  # the legacy format is several pickles in a row
            strings: list[str] = []
            for op, arg, _pos in pickletools.genops(stream):
                if isinstance(arg, str):
                    strings.append(arg)
                if op.name in ("GLOBAL", "INST"):
                    found.append(str(arg).replace(" ", "."))
                elif op.name == "STACK_GLOBAL" and len(strings) >= 2:
                    found.append(f"{strings[-2]}.{strings[-1]}")
            if stream.tell() >= len(stream.getbuffer()):
                break
    except Exception:  # a corrupt stream: report what was found so far
        pass
    return [g for g in found if not g.startswith(("torch.", "collections.", "_codecs."))]


def _zip_problem(path: Path) -> str | None:
    """What is wrong with the zip container at ``path`` (None: fine or not a zip file)."""
    try:
        if not zipfile.is_zipfile(path):
            return None  # the legacy (pre-1.6) format or not a torch file: torch.load decides
        with zipfile.ZipFile(path) as z:
            for info in z.infolist():
                if info.compress_type != zipfile.ZIP_STORED:
                    return f"entry {info.filename!r} is compressed, torch.save never compresses"
            bad = z.testzip()
    except Exception as exc:  # a malformed container: whatever zipfile raises, it is corrupt
        return f"{type(exc).__name__}: {exc}"
    return None if bad is None else f"CRC32 mismatch in {bad!r}"
