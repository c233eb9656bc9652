"""Demonstration data for the embedded policy: an episode protocol, readers, chunked batches.

Episodes come from the scripted expert's recordings (``assistron.sim.recording``, a
LeRobotDataset-v3-like layout: ``observation.images.exterior``, ``observation.images.wrist``,
``observation.state`` (8), ``action`` (8), one ``task`` prompt per episode) or from anything that
follows :class:`EpisodeSource` -- e.g. :func:`synthetic_episodes` for tests. Only camera frames,
the proprioceptive state, the actions and the prompt are read: never privileged object poses.
"""

from __future__ import annotations

import math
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

CAMERA_KEYS = {"exterior": "observation.images.exterior", "wrist": "observation.images.wrist"}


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
) -> list[Episode]:
    """Episodes under ``root`` via ``assistron.sim.recording.EpisodeReader``.

    ``image_size`` downscales frames while loading (keeps memory small; the recorded resolution
    is kept in :attr:`Episode.source_hw`); ``tasks`` keeps only those prompts.
    Raises FileNotFoundError when ``root`` holds no recording.
    """
    root = Path(root)
    if not (root / "meta" / "info.json").exists():
        raise FileNotFoundError(
            f"no recording at {root} (meta/info.json missing): record expert demonstrations "
            "first (`assistron policy record --out DIR`) or pass --data pointing at a recording"
        )
    from assistron.sim.recording import EpisodeReader

    reader = EpisodeReader(root)
    keys = [CAMERA_KEYS.get(c, c) for c in cameras] + ["observation.state", "action"]
    out = []
    for i in range(reader.num_episodes):
        if tasks is not None and reader.episodes[i].task not in tasks:
            continue
        ep = reader.load_episode(i, keys)
        images = {c: np.asarray(ep.frames[CAMERA_KEYS.get(c, c)]) for c in cameras}
        hw = tuple(int(x) for x in next(iter(images.values())).shape[1:3])
        if image_size is not None:
            images = {c: resize_frames(v, image_size) for c, v in images.items()}
        out.append(
            Episode(
                images,
                np.asarray(ep.frames["observation.state"], np.float32),
                np.asarray(ep.frames["action"], np.float32),
                ep.task,
                hw,
            )
        )
        if max_episodes is not None and len(out) >= max_episodes:
            break
    if not out:
        which = f" for tasks {list(tasks)}" if tasks else ""
        raise DataError(f"{root} holds no episodes{which}; record demonstrations first")
    return out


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
