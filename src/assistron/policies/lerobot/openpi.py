"""openpi's pi0.5-DROID as a LeRobot checkpoint: ``assistron policy import-openpi SRC OUT``.

``SRC`` is what openpi's own JAX -> PyTorch converter writes
(``examples/convert_jax_model_to_pytorch.py --config_name pi05_droid``): ``model.safetensors`` in
openpi's ``PI0Pytorch`` key layout, the converter's ``config.json`` and the checkpoint's
``assets/droid/norm_stats.json`` (or a ``norm_stats.json`` beside the weights). ``OUT`` is a folder
``--policy lerobot:OUT`` loads as LeRobot's own ``PI05Policy``: ``config.json`` (openpi's
``pi05_droid`` layout), ``model.safetensors`` (the converter's file byte for byte, every key and
shape checked first), the processors (quantile statistics as openpi normalizes, the tokenizer) and
``assistron.json`` (:mod:`.sidecar`: the ``droid`` action space, the speed factor, default
1/3, and the camera mapping). ``docs/decisions.md`` has the layout and the ``+ 1e-6``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import logging
import os
import shutil
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from assistron.core.action_space import AUTHORS_SPEED, check_speed
from assistron.errors import ConfigError, DataError, MissingFileError
from assistron.policies.lerobot.policy import ObservationMap
from assistron.policies.lerobot.sidecar import Sidecar, write_sidecar
from assistron.util.files import tmp_name

logger = logging.getLogger(__name__)

OPENPI_EPSILON = 1e-6
"""openpi's ``Normalize._normalize_quantile``: ``(x - q01) / (q99 - q01 + 1e-6) * 2 - 1``."""
DEFAULT_TOKENIZER = "google/paligemma-3b-pt-224"
"""PaliGemma's tokenizer (the one openpi's ``paligemma_tokenizer.model`` is), LeRobot's default."""
WEIGHTS = "model.safetensors"
NORM_STATS = "norm_stats.json"
STATE_DIM = 8
ACTION_DIM = 8
IMAGE_SIZE = 224
PI05_DROID_HORIZON = 15
PROMPT_TOKENS = 200
"""openpi's ``Pi0Config.max_token_len`` for pi0.5."""

BASE, LEFT_WRIST, RIGHT_WRIST = (
    "observation.images.base_0_rgb",
    "observation.images.left_wrist_0_rgb",
    "observation.images.right_wrist_0_rgb",
)
DROID_FEATURES = ObservationMap(
    cameras={"exterior_image": BASE, "wrist_image": LEFT_WRIST},
    state=("joint_position", "gripper_position"),
    action_indices=tuple(range(ACTION_DIM)),
)
"""openpi's ``DroidInputs`` for pi0.5: exterior -> base_0_rgb, wrist -> left_wrist_0_rgb, the
right wrist masked; state = joints + gripper; the first 8 action dims (``DroidOutputs``)."""

_CONVERTER_HINT = (
    "point SRC at the folder openpi's converter wrote (`uv run "
    "examples/convert_jax_model_to_pytorch.py --config_name pi05_droid --checkpoint_dir ... "
    "--output_path SRC`, docs/lerobot.md)"
)


# ----------------------------------------------------------------------------- statistics
@dataclass(frozen=True, eq=False)
class QuantileStats:
    """One key of openpi's ``norm_stats.json`` (float64 arrays of one length)."""

    q01: np.ndarray
    q99: np.ndarray
    mean: np.ndarray | None = None
    std: np.ndarray | None = None


def find_norm_stats(src: Path) -> Path:
    """``SRC/norm_stats.json``, else ``SRC/assets/droid/norm_stats.json``, else the one
    ``SRC/assets/*/norm_stats.json``."""
    for path in (src / NORM_STATS, src / "assets" / "droid" / NORM_STATS):
        if path.is_file():
            return path
    found = sorted((src / "assets").glob(f"*/{NORM_STATS}"))
    if len(found) == 1:
        return found[0]
    where = f"{src / NORM_STATS} or {src / 'assets' / 'droid' / NORM_STATS}"
    if found:
        raise MissingFileError(
            f"{src} holds several statistics ({', '.join(str(p) for p in found)}); pick one with "
            "--norm-stats PATH (pi05_droid's are assets/droid/norm_stats.json)"
        )
    raise MissingFileError(
        f"no openpi statistics at {where}; openpi's converter copies the checkpoint's assets "
        "folder beside the weights: copy assets/droid/norm_stats.json of the pi05_droid "
        "checkpoint there, or pass --norm-stats PATH"
    )


def read_norm_stats(path: Path) -> dict[str, QuantileStats]:
    """openpi's ``norm_stats.json`` (``{"norm_stats": {key: {mean, std, q01, q99}}}``, the
    format of ``openpi.shared.normalize.save``) -> ``{"state": ..., "actions": ...}``."""
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError as exc:
        raise MissingFileError(f"no statistics file at {path}") from exc
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataError(
            f"{path} is not readable JSON ({exc}); pass openpi's norm_stats.json"
        ) from exc
    stats = data.get("norm_stats") if isinstance(data, dict) else None
    if not isinstance(stats, dict):
        raise DataError(
            f"{path} is not openpi's statistics format (a top-level 'norm_stats' dict of "
            "{mean, std, q01, q99} per key, as openpi.shared.normalize.save writes)"
        )
    out = {}
    for key in ("state", "actions"):
        if key not in stats:
            raise DataError(f"{path} has no '{key}' statistics (has {sorted(stats)})")
        out[key] = _quantile_stats(stats[key], f"{path}: '{key}'")
    return out


def _quantile_stats(entry: Any, where: str) -> QuantileStats:
    if not isinstance(entry, dict) or entry.get("q01") is None or entry.get("q99") is None:
        raise DataError(
            f"{where} lacks q01/q99: pi0.5 normalizes with quantiles (openpi's "
            "use_quantile_norm); recompute them with openpi's scripts/compute_norm_stats.py"
        )
    arrays = {
        k: _vector(entry[k], f"{where}.{k}")
        for k in ("q01", "q99", "mean", "std")
        if entry.get(k) is not None
    }
    sizes = {k: v.size for k, v in arrays.items()}
    if len(set(sizes.values())) != 1:
        raise DataError(f"{where}: the statistics differ in length ({sizes})")
    if np.any(arrays["q99"] - arrays["q01"] + OPENPI_EPSILON <= 0):
        raise DataError(f"{where}: q99 < q01 on some dim; the statistics are corrupt")
    return QuantileStats(**arrays)


def _vector(value: Any, where: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DataError(f"{where} is not a list of numbers") from exc
    if arr.ndim != 1 or arr.size == 0 or not np.all(np.isfinite(arr)):
        raise DataError(f"{where} must be a non-empty list of finite numbers; got {arr.shape}")
    return arr


def lerobot_stats(
    stats: Mapping[str, QuantileStats], state_dim: int = STATE_DIM, action_dim: int = ACTION_DIM
) -> dict[str, dict[str, np.ndarray]]:
    """openpi's statistics as LeRobot's QUANTILES stats (``observation.state`` / ``action``).

    The first ``state_dim`` / ``action_dim`` dims (openpi normalizes the state with the first
    ``len(state)`` of its statistics and returns the first 8 unnormalized action dims), with
    ``q99 + 1e-6`` as ``q99`` so that LeRobot's ``(x - q01) / (q99 - q01)`` is openpi's
    ``(x - q01) / (q99 - q01 + 1e-6)`` (see the module docstring).
    """
    out: dict[str, dict[str, np.ndarray]] = {}
    for key, name, dim in (
        ("state", "observation.state", state_dim),
        ("actions", "action", action_dim),
    ):
        s = stats[key]
        if s.q01.size < dim:
            raise DataError(
                f"the '{key}' statistics have {s.q01.size} dims; pi05_droid needs >= {dim} "
                "(7 joints + gripper)"
            )
        entry = {"q01": s.q01[:dim], "q99": s.q99[:dim] + OPENPI_EPSILON}
        if s.mean is not None and s.std is not None:
            entry["mean"], entry["std"] = s.mean[:dim], s.std[:dim]
        out[name] = {k: v.astype(np.float32) for k, v in entry.items()}
    return out


# ----------------------------------------------------------------------------- the source
@dataclass(frozen=True)
class OpenpiSource:
    """A checked openpi PyTorch folder: weights, statistics and the converter's settings."""

    folder: Path
    weights: Path
    norm_stats: Path
    horizon: int
    action_dim: int
    dtype: torch.dtype


def read_source(src: str | Path, norm_stats: str | Path | None = None) -> OpenpiSource:
    """The converter's folder, checked (MissingFileError / DataError name the fix)."""
    folder = Path(src).expanduser()
    if not folder.is_dir():
        raise MissingFileError(f"no folder at {folder}; {_CONVERTER_HINT}")
    weights = folder / WEIGHTS
    if not weights.is_file():
        raise MissingFileError(f"{folder} has no {WEIGHTS}; {_CONVERTER_HINT}")
    stats = Path(norm_stats).expanduser() if norm_stats is not None else find_norm_stats(folder)
    if not stats.is_file():
        raise MissingFileError(f"no statistics file at {stats}; pass openpi's norm_stats.json")
    conf = _converter_config(folder)
    precision = conf.get("precision", "bfloat16")
    dtypes = {"bfloat16": torch.bfloat16, "float32": torch.float32}
    if precision not in dtypes:
        raise DataError(
            f"{folder}/config.json: precision {precision!r}; LeRobot's pi0.5 runs bfloat16 or "
            "float32: convert again with --precision bfloat16"
        )
    return OpenpiSource(
        folder,
        weights,
        stats,
        horizon=_positive(conf.get("action_horizon", PI05_DROID_HORIZON), "action_horizon", folder),
        action_dim=_positive(conf.get("action_dim", 32), "action_dim", folder),
        dtype=dtypes[precision],
    )


def _converter_config(folder: Path) -> dict[str, Any]:
    path = folder / "config.json"
    if not path.is_file():
        logger.info("%s has no converter config.json: assuming pi05_droid's 15 x 32", folder)
        return {}
    try:
        conf = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataError(f"{path} is not readable JSON ({exc}); {_CONVERTER_HINT}") from exc
    if not isinstance(conf, dict):
        raise DataError(f"{path} is not the converter's config (a dict); {_CONVERTER_HINT}")
    if "type" in conf:
        raise ConfigError(
            f"{folder} is already a LeRobot checkpoint (config.json has 'type'); load it with "
            f"--policy lerobot:{folder}"
        )
    return conf


def _positive(value: Any, name: str, folder: Path) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise DataError(f"{folder}/config.json: {name} must be a positive integer; got {value!r}")
    return value


# ----------------------------------------------------------------------------- the model
def pi05_droid_config(
    source: OpenpiSource, tokenizer: str = DEFAULT_TOKENIZER, device: str = "cpu"
) -> Any:
    """LeRobot's ``PI05Config`` for openpi's ``pi05_droid`` (see the module docstring)."""
    from lerobot.configs import FeatureType, PolicyFeature
    from lerobot.policies.pi05 import PI05Config

    view = PolicyFeature(FeatureType.VISUAL, (3, IMAGE_SIZE, IMAGE_SIZE))
    inputs = {
        BASE: view,
        LEFT_WRIST: view,
        RIGHT_WRIST: view,
        "observation.state": PolicyFeature(FeatureType.STATE, (STATE_DIM,)),
    }
    return PI05Config(
        device=device,
        dtype=source.dtype,
        chunk_size=source.horizon,
        n_action_steps=source.horizon,
        max_action_dim=source.action_dim,
        image_resolution=(IMAGE_SIZE, IMAGE_SIZE),
        tokenizer_max_length=PROMPT_TOKENS,
        text_tokenizer_name=str(tokenizer),
        input_features=inputs,
        output_features={"action": PolicyFeature(FeatureType.ACTION, (ACTION_DIM,))},
    )


def weight_shapes(path: Path) -> dict[str, tuple[int, ...]]:
    """Every tensor's shape in a safetensors file, from its header (no weights read)."""
    from safetensors import SafetensorError, safe_open

    try:
        with safe_open(str(path), framework="pt") as f:
            return {k: tuple(f.get_slice(k).get_shape()) for k in f.keys()}
    except (SafetensorError, OSError, ValueError) as exc:
        raise DataError(
            f"{path} is not a readable safetensors file ({exc}); {_CONVERTER_HINT}"
        ) from exc


def _quiet(fn: Any, *args: Any) -> Any:
    """``fn(*args)`` with its prints (LeRobot's loader reports on stdout) sent to the log."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        result = fn(*args)
    for line in out.getvalue().splitlines():
        logger.debug("lerobot: %s", line)
    return result


def convert_keys(policy: Any, state_dict: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """openpi's key names -> the policy's, by LeRobot's own ``_convert_openpi_state_dict``
    (a pi0 checkpoint is refused by name first: its keys would only look like shape errors)."""
    pi0_keys = [k for k in state_dict if k.startswith(("state_proj.", "action_time_mlp_"))]
    if pi0_keys and type(policy).__name__.startswith("PI05"):
        raise ConfigError(
            f"the weights hold {pi0_keys[0]}: a pi0 checkpoint, not pi0.5; import-openpi "
            "imports openpi's pi05 checkpoints (pi05_droid)"
        )
    return _quiet(policy._convert_openpi_state_dict, state_dict)


def check_against(policy: Any, shapes: Mapping[str, tuple[int, ...]], path: Path) -> None:
    """Refuse weights whose converted keys or shapes differ from ``policy``'s (DataError)."""
    meta = {k: torch.empty(s, device="meta") for k, s in shapes.items()}
    got = {k: tuple(v.shape) for k, v in convert_keys(policy, meta).items()}
    want = {k: tuple(v.shape) for k, v in policy.state_dict().items()}
    problems = [f"missing {k}" for k in sorted(set(want) - set(got))]
    problems += [f"unexpected {k}" for k in sorted(set(got) - set(want))]
    both = sorted(set(got) & set(want))
    problems += [f"{k}: {got[k]} here, {want[k]} in pi0.5" for k in both if got[k] != want[k]]
    if problems:
        raise DataError(
            f"{path} does not fit LeRobot's pi0.5 with pi05_droid's layout ({len(problems)} "
            f"problems: {'; '.join(problems[:4])}{' ...' if len(problems) > 4 else ''}); "
            + _CONVERTER_HINT
        )


def meta_policy(cfg: Any) -> Any:
    """LeRobot's ``PI05Policy`` for ``cfg`` on the meta device (shapes only, no memory)."""
    from lerobot.policies.pi05 import PI05Policy

    device, cfg.device = cfg.device, "meta"
    try:
        with torch.device("meta"):
            return PI05Policy(cfg)
    finally:
        cfg.device = device


def load_openpi_layout(policy: Any, path: Path) -> None:
    """Load a safetensors file in openpi's (or LeRobot's) key layout into ``policy``, strictly.

    The same steps as LeRobot's ``PI05Policy.from_pretrained`` (its own key conversion), but a
    missing, unexpected or misshapen tensor is a :class:`ConfigError` instead of a printed
    warning and a model left with random weights.
    """
    from safetensors.torch import load_file

    try:
        state = load_file(str(path), device="cpu")
    except Exception as exc:  # safetensors raises its own error types and OSError
        raise ConfigError(f"{path} is not a readable safetensors file ({exc})") from exc
    converted = convert_keys(policy, state)
    try:
        missing, unexpected = policy.load_state_dict(converted, strict=False)
    except RuntimeError as exc:  # size mismatches
        raise ConfigError(f"{path} does not fit this checkpoint's config: {exc}") from exc
    if missing or unexpected:
        names = [*(f"missing {k}" for k in missing), *(f"unexpected {k}" for k in unexpected)]
        raise ConfigError(
            f"{path} does not fit this checkpoint's config ({'; '.join(names[:4])}"
            f"{' ...' if len(names) > 4 else ''}); re-import it (assistron policy import-openpi)"
        )


# ----------------------------------------------------------------------------- the import
def import_openpi(
    src: str | Path,
    out: str | Path,
    *,
    norm_stats: str | Path | None = None,
    tokenizer: str = DEFAULT_TOKENIZER,
    speed: float = AUTHORS_SPEED,
    overwrite: bool = False,
) -> dict[str, Any]:
    """Write ``out`` from openpi's PyTorch folder ``src`` (see the module docstring); returns a
    summary. Nothing is written unless every check passes; ``out`` appears whole or not at all.
    """
    from lerobot.policies.pi05.processor_pi05 import make_pi05_pre_post_processors

    speed = check_speed(speed)
    source = read_source(src, norm_stats)
    target = Path(out).expanduser()
    _check_target(target, source.folder, overwrite)
    stats = read_norm_stats(source.norm_stats)
    cfg = pi05_droid_config(source, tokenizer)
    check_against(meta_policy(cfg), weight_shapes(source.weights), source.weights)
    sidecar = Sidecar(
        action_space="droid",
        speed=speed,
        fps=15.0,
        features=DROID_FEATURES,
        source={
            "importer": "assistron policy import-openpi",
            "openpi_config": "pi05_droid",
            "weights": str(source.weights.resolve()),
            "norm_stats": str(source.norm_stats.resolve()),
            "q99_plus": OPENPI_EPSILON,
        },
    )
    try:
        pre, post = make_pi05_pre_post_processors(cfg, lerobot_stats(stats))
    except (OSError, ValueError) as exc:  # not found / offline; a malformed name
        raise ConfigError(
            f"could not load the tokenizer {tokenizer!r} ({exc}); PaliGemma's is gated on the "
            "hub: accept its license, `hf download google/paligemma-3b-pt-224 --include "
            "'tokenizer*' special_tokens_map.json --local-dir DIR` and pass --tokenizer DIR"
        ) from exc
    staging = tmp_name(target)
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    # the tokenizer is saved into OUT with the processors (what loading reads); the config names
    # PaliGemma's hub id, never the --tokenizer folder of this machine
    portable = dataclasses.replace(cfg, text_tokenizer_name=DEFAULT_TOKENIZER)
    try:
        portable.save_pretrained(staging)
        pre.save_pretrained(staging)
        post.save_pretrained(staging)
        shutil.copyfile(source.norm_stats, staging / f"openpi_{NORM_STATS}")
        shutil.copyfile(source.weights, staging / WEIGHTS)  # not a link: converters rewrite
        write_sidecar(staging, sidecar)
        if target.exists():
            shutil.rmtree(target)
        os.replace(staging, target)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    logger.info(
        "imported %s -> %s (pi05_droid, %d x %d)",
        source.folder,
        target,
        source.horizon,
        source.action_dim,
    )
    return {
        "out": str(target),
        "policy": f"lerobot:{target}",
        "chunk": source.horizon,
        "action_dim": source.action_dim,
        "dtype": str(source.dtype).removeprefix("torch."),
        "action_space": "droid",
        "speed": sidecar.speed,
        "norm_stats": str(source.norm_stats),
    }


def _check_target(target: Path, src: Path, overwrite: bool) -> None:
    if target.resolve() == src.resolve():
        raise ConfigError(f"OUT {target} is SRC; write the LeRobot checkpoint to a new folder")
    if target.exists() and not target.is_dir():
        raise ConfigError(f"OUT {target} is a file; pass a folder")
    if target.is_dir() and any(target.iterdir()) and not overwrite:
        raise ConfigError(f"OUT {target} is not empty; pass --overwrite to replace it")
