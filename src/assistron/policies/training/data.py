"""Demonstration data for the embedded policy: an episode protocol, readers, chunked batches.

Episodes come from the scripted expert's recordings (``assistron.recording``, a
LeRobotDataset-v3-like layout: ``observation.images.exterior``, ``observation.images.wrist``,
``observation.state`` (8), ``action`` (8), one ``task`` prompt per episode) or from anything that
follows :class:`EpisodeSource` -- e.g. :func:`synthetic_episodes` for tests. Only camera frames,
the proprioceptive state, the actions and the prompt are read: never privileged object poses.
:func:`read_episodes` with ``image_size`` caches the decoded, downscaled frames beside the
recording (``<root>/cache/frames_<size>.<camera>.npy``, uint8 ``(frames, size, size, 3)``, and
the manifest ``frames_<size>.json``, the commit marker) and memory-maps them later; a cache that
does not match its recording is logged, rebuilt and never used as is. Why and how it is checked:
``docs/decisions.md``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch
from torch import Tensor

from assistron.errors import DataError
from assistron.policies.embedded.config import EmbeddedPolicyConfig
from assistron.policies.embedded.processor import EmbeddedProcessor, QuantileStats
from assistron.util.files import atomic_write_bytes, fsync_path, tmp_name

CAMERA_KEYS = {"exterior": "observation.images.exterior", "wrist": "observation.images.wrist"}

logger = logging.getLogger(__name__)

FRAME_CACHE_DIR = "cache"
FRAME_CACHE_FORMAT = "assistron-frame-cache/1"
_RESIZE_METHOD = "torch-bilinear-antialias-round"  # resize_frames; change it -> caches rebuild


@dataclass
class Episode:
    """One demonstration: T frames per camera (T, H, W, 3) uint8, state (T, 8), action (T, 8).

    ``source_hw``: the recorded camera resolution, when ``images`` were downscaled on loading.
    """

    images: dict[str, np.ndarray]
    state: np.ndarray
    action: np.ndarray
    task: str
    source_hw: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        t = len(self.action)
        if t == 0:
            raise DataError(f"episode for task {self.task!r} has no frames")
        if self.state.shape[0] != t or any(v.shape[0] != t for v in self.images.values()):
            raise DataError(
                f"episode for task {self.task!r}: cameras, state and action lengths differ "
                f"({ {k: v.shape[0] for k, v in self.images.items()} }, {self.state.shape[0]}, {t})"
            )

    def __len__(self) -> int:
        return len(self.action)


@runtime_checkable
class EpisodeSource(Protocol):
    """Anything indexable that yields :class:`Episode` objects (the fallback protocol)."""

    def __len__(self) -> int: ...

    def __getitem__(self, index: int) -> Episode: ...


def _get(frame: Mapping[str, Any], *keys: str) -> Any:
    for k in keys:
        if k in frame:
            return frame[k]
    raise KeyError(f"none of {keys} in {sorted(frame)}")


def episode_from_mapping(
    d: Mapping[str, Any], cameras: Sequence[str] = ("exterior", "wrist")
) -> Episode:
    """An :class:`Episode` from a dict of arrays with LeRobot keys (or short ones)."""
    images = {
        c: np.asarray(_get(d, CAMERA_KEYS.get(c, c), f"{c}_image", c), dtype=np.uint8)
        for c in cameras
    }
    state = np.asarray(_get(d, "observation.state", "state"), dtype=np.float32)
    action = np.asarray(_get(d, "action", "actions"), dtype=np.float32)
    task = d.get("task", d.get("prompt"))
    if isinstance(task, (list, tuple, np.ndarray)):
        task = str(task[0])
    if not task:
        raise DataError("episode has no 'task' prompt; record the instruction per episode")
    return Episode(images, state, action, str(task))


def resize_frames(frames: np.ndarray, size: int, block: int = 256) -> np.ndarray:
    """(T, H, W, 3) uint8 -> (T, size, size, 3) uint8, with the antialiased bilinear resampling
    the policy applies at inference (:meth:`EmbeddedProcessor.preprocess_images`)."""
    if tuple(frames.shape[1:3]) == (size, size):
        return frames
    out = []
    for i in range(0, len(frames), block):
        x = torch.from_numpy(np.ascontiguousarray(frames[i : i + block])).permute(0, 3, 1, 2)
        x = torch.nn.functional.interpolate(
            x.float() / 255.0,
            size=(size, size),
            mode="bilinear",
            antialias=True,
            align_corners=False,
        )
        out.append((x * 255.0).round().clamp(0, 255).to(torch.uint8).permute(0, 2, 3, 1).numpy())
    return np.concatenate(out)


def read_episodes(
    root: str | Path,
    cameras: Sequence[str] = ("exterior", "wrist"),
    image_size: int | None = None,
    max_episodes: int | None = None,
    tasks: Sequence[str] | None = None,
    cache: bool = True,
) -> list[Episode]:
    """Episodes under ``root`` via ``assistron.recording.EpisodeReader``.

    ``image_size`` downscales frames while loading (keeps memory small; the recorded resolution
    is kept in :attr:`Episode.source_hw`); ``tasks`` keeps only those prompts.
    ``cache`` (with ``image_size``): use, or write, the downscaled-frame cache beside the
    recording (module docstring); cached frames are memory-mapped, read-only arrays. The cache
    is written only by a read that covers every episode (no ``tasks`` / ``max_episodes``
    restriction); restricted reads still use a valid one.
    Raises FileNotFoundError when ``root`` holds no recording.
    """
    root = Path(root)
    if not (root / "meta" / "info.json").exists():
        raise FileNotFoundError(
            f"no recording at {root} (meta/info.json missing): record expert demonstrations "
            "first (`assistron policy record --out DIR`) or pass --data pointing at a recording"
        )
    from assistron.recording import EpisodeReader

    reader = EpisodeReader(root)
    selected = [
        i for i in range(reader.num_episodes) if tasks is None or reader.episodes[i].task in tasks
    ]
    if max_episodes is not None:
        selected = selected[: max(0, max_episodes)]
    if not selected:
        which = f" for tasks {list(tasks)}" if tasks else ""
        raise DataError(f"{root} holds no episodes{which}; record demonstrations first")
    if cache and image_size is not None:
        frames = _load_frame_cache(reader, cameras, image_size)
        if frames is None and len(selected) == reader.num_episodes:
            frames = _build_frame_cache(reader, cameras, image_size)
        if frames is not None:
            arrays, offsets, source_hw = frames
            out = []
            for i in selected:
                ep = reader.load_episode(i, ["observation.state", "action"])
                lo, hi = offsets[i], offsets[i + 1]
                out.append(
                    Episode(
                        {c: arrays[c][lo:hi] for c in cameras},
                        np.asarray(ep.frames["observation.state"], np.float32),
                        np.asarray(ep.frames["action"], np.float32),
                        ep.task,
                        source_hw,
                    )
                )
            return out
    return [_decode_episode(reader, i, cameras, image_size) for i in selected]


def _decode_episode(
    reader: Any, index: int, cameras: Sequence[str], image_size: int | None
) -> Episode:
    """Episode ``index`` with its videos decoded (and downscaled to ``image_size``)."""
    keys = [CAMERA_KEYS.get(c, c) for c in cameras] + ["observation.state", "action"]
    ep = reader.load_episode(index, keys)
    images = {c: np.asarray(ep.frames[CAMERA_KEYS.get(c, c)]) for c in cameras}
    hw = tuple(int(x) for x in next(iter(images.values())).shape[1:3])
    if image_size is not None:
        images = {c: resize_frames(v, image_size) for c, v in images.items()}
    return Episode(
        images,
        np.asarray(ep.frames["observation.state"], np.float32),
        np.asarray(ep.frames["action"], np.float32),
        ep.task,
        hw,
    )


# ------------------------------------------------------------------------------- frame cache
def frame_cache_paths(
    root: str | Path, image_size: int, cameras: Sequence[str] = ("exterior", "wrist")
) -> tuple[Path, dict[str, Path]]:
    """(manifest, {camera: array file}) of the ``image_size`` frame cache of recording ``root``."""
    base = Path(root) / FRAME_CACHE_DIR
    return base / f"frames_{image_size}.json", {
        c: base / f"frames_{image_size}.{c}.npy" for c in cameras
    }


def _recording_fingerprint(reader: Any, cameras: Sequence[str]) -> str:
    """Digest of what the cached frames derive from: every committed episode's index, task,
    length, frame range, video paths and video digests (sizes and mtimes where a recording
    carries no digests), the cameras' recorded shapes and the resize method."""
    h = hashlib.sha256()
    keys = [CAMERA_KEYS.get(c, c) for c in cameras]
    head = [_RESIZE_METHOD, list(cameras), [list(reader.features[k].shape) for k in keys]]
    h.update(json.dumps(head).encode())
    for ep in reader.episodes:
        item: list[Any] = [ep.index, ep.task, ep.length, ep.from_index, ep.to_index]
        for k in keys:
            digest = ep.sha256.get(k)
            if digest is None:
                st = (reader.root / ep.video_paths[k]).stat()
                digest = f"size={st.st_size},mtime_ns={st.st_mtime_ns}"
            item.append([ep.video_paths[k], digest])
        h.update(json.dumps(item).encode())
    return h.hexdigest()


def _array_sha256(arr: np.ndarray, block: int = 4096) -> str:
    h = hashlib.sha256()
    for i in range(0, len(arr), block):
        h.update(np.ascontiguousarray(arr[i : i + block]).data)
    return h.hexdigest()


def _load_frame_cache(
    reader: Any, cameras: Sequence[str], image_size: int
) -> tuple[dict[str, np.ndarray], list[int], tuple[int, int]] | None:
    """The cached frames ({camera: memmap}, episode offsets, source hw) if present and valid;
    ``None`` (and a log line saying why, when a cache exists) otherwise."""
    manifest_path, files = frame_cache_paths(reader.root, image_size, cameras)
    if not manifest_path.exists():
        return None
    try:
        manifest = json.loads(manifest_path.read_text())
        lengths = [int(e.length) for e in reader.episodes]
        problem = None
        if manifest.get("format") != FRAME_CACHE_FORMAT:
            problem = f"format {manifest.get('format')!r}"
        elif manifest.get("image_size") != image_size:
            problem = f"image_size {manifest.get('image_size')}"
        elif manifest.get("num_episodes") != reader.num_episodes:
            problem = (
                f"{manifest.get('num_episodes')} cached episodes, the recording has "
                f"{reader.num_episodes}"
            )
        elif manifest.get("episode_lengths") != lengths:
            problem = "episode lengths differ"
        elif manifest.get("recording") != _recording_fingerprint(reader, cameras):
            problem = "the recording changed"
        elif not set(cameras) <= set(manifest.get("cameras", {})):
            problem = f"cameras {sorted(manifest.get('cameras', {}))}"
        if problem is not None:
            logger.warning("frame cache %s is stale (%s): rebuilding it", manifest_path, problem)
            return None
        arrays = {}
        shape = (sum(lengths), image_size, image_size, 3)
        for c in cameras:
            arr = np.load(files[c], mmap_mode="r", allow_pickle=False)
            if arr.dtype != np.uint8 or arr.shape != shape:
                raise ValueError(f"{files[c]} holds {arr.dtype} {arr.shape}, not uint8 {shape}")
            if _array_sha256(arr) != manifest["cameras"][c]["sha256"]:
                raise ValueError(f"{files[c]} does not match its digest")
            arrays[c] = arr
        source_hw = tuple(int(x) for x in manifest["source_hw"])
    except (OSError, ValueError, KeyError, TypeError) as exc:  # truncated / garbled files
        logger.warning("frame cache %s is corrupt (%s): rebuilding it", manifest_path, exc)
        return None
    offsets = np.concatenate([[0], np.cumsum(lengths)]).tolist()
    return arrays, offsets, (source_hw[0], source_hw[1])


def _build_frame_cache(
    reader: Any, cameras: Sequence[str], image_size: int
) -> tuple[dict[str, np.ndarray], list[int], tuple[int, int]] | None:
    """Decode every episode, write the cache (temp files, then ``os.replace``; the manifest
    last) and return it memory-mapped; ``None`` if it cannot be written (read-only recording)."""
    manifest_path, files = frame_cache_paths(reader.root, image_size, cameras)
    lengths = [int(e.length) for e in reader.episodes]
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(int).tolist()
    tmp = {c: tmp_name(p) for c, p in files.items()}
    shape = (offsets[-1], image_size, image_size, 3)
    logger.info(
        "decoding %d episodes (%d frames) of %s into the frame cache %s",
        reader.num_episodes,
        offsets[-1],
        reader.root,
        manifest_path.parent,
    )
    try:
        manifest_path.parent.mkdir(parents=True, exist_ok=True)
        for p in manifest_path.parent.glob(f"frames_{image_size}.*.tmp-*"):
            p.unlink(missing_ok=True)  # left by a build that was stopped
        out = {
            c: np.lib.format.open_memmap(tmp[c], mode="w+", dtype=np.uint8, shape=shape)
            for c in cameras
        }
    except OSError as exc:
        logger.warning("cannot write the frame cache in %s (%s): decoding only", reader.root, exc)
        return None
    digests = {c: hashlib.sha256() for c in cameras}
    source_hw: tuple[int, int] | None = None
    try:
        for i in range(reader.num_episodes):
            episode = _decode_episode(reader, i, cameras, image_size)
            images = episode.images
            source_hw = source_hw or episode.source_hw
            if episode.source_hw != source_hw:
                raise DataError(
                    f"{reader.root}: episode {i} is {episode.source_hw}, others {source_hw}"
                )
            for c in cameras:
                out[c][offsets[i] : offsets[i + 1]] = images[c]
                digests[c].update(np.ascontiguousarray(images[c]).data)
        for c in cameras:
            out[c].flush()
            del out[c]
            fsync_path(tmp[c])
        manifest = {
            "format": FRAME_CACHE_FORMAT,
            "image_size": image_size,
            "resize": _RESIZE_METHOD,
            "recording": _recording_fingerprint(reader, cameras),
            "num_episodes": reader.num_episodes,
            "num_frames": offsets[-1],
            "episode_lengths": lengths,
            "source_hw": list(source_hw or (0, 0)),
            "cameras": {
                c: {"file": files[c].name, "sha256": digests[c].hexdigest()} for c in cameras
            },
        }
        manifest_path.unlink(missing_ok=True)  # the old manifest must not vouch for new arrays
        for c in cameras:
            os.replace(tmp[c], files[c])
        atomic_write_bytes(manifest_path, (json.dumps(manifest, indent=1) + "\n").encode())
        fsync_path(manifest_path.parent)
    except OSError as exc:
        logger.warning("cannot write the frame cache in %s (%s): decoding only", reader.root, exc)
        return None
    finally:
        for p in tmp.values():
            p.unlink(missing_ok=True)
    arrays = {c: np.load(files[c], mmap_mode="r", allow_pickle=False) for c in cameras}
    return arrays, offsets, (source_hw[0], source_hw[1]) if source_hw else (0, 0)


def synthetic_episodes(
    num_episodes: int = 8,
    length: int = 24,
    image_hw: tuple[int, int] = (32, 32),
    tasks: Sequence[str] = ("open the drawer", "put the grape in the drawer"),
    seed: int = 0,
) -> list[Episode]:
    """Small toy demonstrations whose actions depend on the task, the state and the image.

    Each task drives the 7 joints toward its own goal posture (proportional control, rad/s) and
    closes the gripper when close; the exterior image shows a bright square whose position
    encodes the first two joints, so the data are learnable from pixels, state and prompt.
    """
    rng = np.random.default_rng(seed)
    goals = {task: rng.uniform(-1.0, 1.0, size=7) for task in tasks}
    h, w = image_hw
    episodes = []
    for i in range(num_episodes):
        task = tasks[i % len(tasks)]
        q = rng.uniform(-1.0, 1.0, size=7)
        grip = 0.0
        ext = np.zeros((length, h, w, 3), np.uint8)
        wri = np.zeros((length, h, w, 3), np.uint8)
        state = np.zeros((length, 8), np.float32)
        action = np.zeros((length, 8), np.float32)
        for k in range(length):
            vel = np.clip(1.5 * (goals[task] - q), -1.0, 1.0)
            grip_cmd = 1.0 if np.linalg.norm(goals[task] - q) < 0.3 else 0.0
            state[k, :7], state[k, 7] = q, grip
            action[k, :7], action[k, 7] = vel, grip_cmd
            r = int((q[0] + 1) / 2 * (h - 6))
            c = int((q[1] + 1) / 2 * (w - 6))
            ext[k, r : r + 6, c : c + 6] = (255, 200, 50)
            wri[k] = int(200 * grip)
            wri[k, :, : w // 2, 2] = 120 if task == tasks[0] else 30
            q = q + vel / 15.0
            grip = grip_cmd
        episodes.append(Episode({"exterior": ext, "wrist": wri}, state, action, task))
    return episodes


def action_chunks(action: np.ndarray, horizon: int) -> np.ndarray:
    """(T, 8) actions -> (T, H, 8) chunks starting at each frame.

    Past the episode end the robot holds still: joint velocities 0, gripper at its last command
    (so the policy learns to stop when a sub-task is done, rather than leaving padded steps
    untrained as a loss mask would).
    """
    t = len(action)
    idx = np.minimum(np.arange(t)[:, None] + np.arange(horizon)[None], t - 1)
    chunks = action[idx].copy()
    beyond = (np.arange(t)[:, None] + np.arange(horizon)[None]) >= t
    chunks[..., :7][beyond] = 0.0
    return chunks


class ChunkDataset:
    """In-memory training set: every frame with its H-step action chunk and its task embedding.

    Images are resized once to the model resolution (uint8), states and actions normalized with
    quantile statistics computed here (and later stored in the checkpoint).
    """

    def __init__(
        self,
        episodes: Iterable[Episode],
        config: EmbeddedPolicyConfig,
        text_embed: Any,
        processor: EmbeddedProcessor | None = None,
        paraphrases: Mapping[str, Sequence[str]] | None = None,
    ) -> None:
        eps = list(episodes)
        if not eps:
            raise DataError("no episodes to train on: record demonstrations first")
        hw = {e.source_hw or tuple(e.images[c].shape[1:3]) for e in eps for c in config.cameras}
        if len(hw) != 1:
            raise DataError(f"episodes mix camera resolutions {sorted(hw)}; record one size")
        image_hw = hw.pop()
        horizon = config.layout.horizon
        actions = np.concatenate([e.action for e in eps]).astype(np.float32)
        states = np.concatenate([e.state for e in eps]).astype(np.float32)
        if actions.shape[1] != config.layout.executed_dims or states.shape[1] != config.state_dim:
            raise DataError(
                f"episodes have {actions.shape[1]}-d actions and {states.shape[1]}-d states; "
                f"the policy expects {config.layout.executed_dims} and {config.state_dim}"
            )
        if processor is None:
            processor = EmbeddedProcessor(
                config, QuantileStats.from_data(actions), QuantileStats.from_data(states), image_hw
            )
        self.processor = processor
        self.tasks = sorted({e.task for e in eps})
        self.task_embeddings = torch.as_tensor(text_embed(self.tasks)).float()
        task_index = {t: i for i, t in enumerate(self.tasks)}
        # Prompt augmentation: each task's canonical prompt plus its paraphrases; a batch draws
        # one wording per sample (the canonical one half of the time).
        variants = [list(paraphrases.get(t, ())) if paraphrases else [] for t in self.tasks]
        self.variant_embeddings = [
            torch.as_tensor(text_embed(v)).float() if v else None for v in variants
        ]
        size = config.image_size
        self.images = {
            c: torch.from_numpy(np.concatenate([resize_frames(e.images[c], size) for e in eps]))
            .permute(0, 3, 1, 2)
            .contiguous()
            for c in config.cameras
        }
        self.state = processor.state_stats.normalize(torch.from_numpy(states))
        chunks = np.concatenate([action_chunks(e.action, horizon) for e in eps])
        self.actions = processor.pad(processor.normalize(torch.from_numpy(chunks)))
        self.task_ids = torch.cat(
            [torch.full((len(e),), task_index[e.task], dtype=torch.long) for e in eps]
        )
        self.num_episodes = len(eps)

    def __len__(self) -> int:
        return int(self.state.shape[0])

    def batch(
        self,
        index: Tensor,
        augment_shift: int = 0,
        generator: torch.Generator | None = None,
        augment_prompts: bool = False,
    ) -> dict[str, Any]:
        """Tensors for frames ``index``: images (B, 3, s, s) in [-1, 1], state, text, actions.

        ``augment_shift``: random image shifts (pixels); ``augment_prompts``: replace half of the
        prompts by a random paraphrase of the same task (if the dataset has paraphrases).
        """
        images = {}
        for c, frames in self.images.items():
            x = frames[index].float() / 127.5 - 1.0
            if augment_shift > 0:
                x = random_shift(x, augment_shift, generator)
            images[c] = x
        task_ids = self.task_ids[index]
        text = self.task_embeddings[task_ids]
        if augment_prompts and any(v is not None for v in self.variant_embeddings):
            text = text.clone()
            pick = torch.rand(len(index), generator=generator) < 0.5
            for i in torch.nonzero(pick).flatten().tolist():
                var = self.variant_embeddings[int(task_ids[i])]
                if var is not None:
                    j = int(torch.randint(0, len(var), (1,), generator=generator))
                    text[i] = var[j]
        return {
            "images": images,
            "state": self.state[index],
            "text": text,
            "actions": self.actions[index],
        }


def random_shift(x: Tensor, pad: int, generator: torch.Generator | None = None) -> Tensor:
    """DrQ-style random translation by up to ``pad`` pixels (replicate padding), per sample."""
    b, _, h, w = x.shape
    shift = torch.randint(-pad, pad + 1, (b, 2), generator=generator).float()
    theta = torch.zeros(b, 2, 3)
    theta[:, 0, 0] = 1.0
    theta[:, 1, 1] = 1.0
    theta[:, 0, 2] = 2.0 * shift[:, 0] / w
    theta[:, 1, 2] = 2.0 * shift[:, 1] / h
    grid = torch.nn.functional.affine_grid(theta, list(x.shape), align_corners=False)
    return torch.nn.functional.grid_sample(
        x, grid, mode="nearest", padding_mode="border", align_corners=False
    )


def split_episodes(
    episodes: Sequence[Episode], val_fraction: float, seed: int = 0
) -> tuple[list[Episode], list[Episode]]:
    """Split by episode (never by frame), keeping at least one training episode."""
    n = len(episodes)
    n_val = min(n - 1, math.floor(n * val_fraction)) if n > 1 else 0
    order = np.random.default_rng(seed).permutation(n)
    val = set(order[:n_val].tolist())
    return (
        [e for i, e in enumerate(episodes) if i not in val],
        [e for i, e in enumerate(episodes) if i in val],
    )
