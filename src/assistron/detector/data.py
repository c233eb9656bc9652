"""Wrist-frame datasets for the interaction detector (paper Appendix, interaction detector).

An *episode* is any mapping with

* ``wrist``: (T, H, W, 3) uint8 wrist-camera frames,
* ``gripper``: (T,) float gripper position in [0, 1] (0 open, 1 closed, DROID convention),
* ``fps``: frame rate in Hz (the 2 s label window is counted at this rate).

Episodes of any origin are accepted (expert, perturbed expert with hesitations / aborted
approaches, teleoperation). :func:`from_recording` adapts the dicts of
``assistron.recording`` (LeRobotDataset-v3-like keys) to this protocol.
"""

from __future__ import annotations

import warnings
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from torch.utils.data import Dataset

from assistron.detector.labels import LabelConfig, label_episode
from assistron.errors import DataError, MissingFileError

Subset = Literal["all", "close", "open"]

WRIST_KEYS: tuple[str, ...] = (
    "wrist",
    "observation.images.wrist",
    "observation.image.wrist",
    "observation.images.wrist_image",
    "observation.images.wrist_left",
)
GRIPPER_KEYS: tuple[str, ...] = (
    "gripper",
    "gripper_state",
    "gripper_position",
    "observation.gripper_state",
    "observation.gripper_position",
    "observation.state.gripper_position",
)


def validate_episode(episode: Mapping[str, Any], name: str = "episode") -> dict[str, Any]:
    """Check an episode against the protocol and return it with numpy arrays."""
    for key in ("wrist", "gripper", "fps"):
        if key not in episode:
            raise DataError(
                f"{name} has no '{key}' (keys: {sorted(episode)}); pass dicts with 'wrist', "
                "'gripper', 'fps' or adapt recordings with assistron.detector.data.from_recording"
            )
    wrist = np.asarray(episode["wrist"])
    gripper = np.asarray(episode["gripper"], dtype=np.float64).reshape(-1)
    fps = float(episode["fps"])
    if wrist.ndim != 4 or wrist.shape[-1] != 3:
        raise DataError(f"{name}: wrist frames must have shape (T, H, W, 3); got {wrist.shape}")
    if wrist.dtype != np.uint8:
        raise DataError(
            f"{name}: wrist frames must be uint8 (0..255); got {wrist.dtype} "
            "(convert with (x * 255).round().astype(np.uint8))"
        )
    if wrist.shape[0] == 0:
        raise DataError(f"{name} has no frames")
    if gripper.shape[0] != wrist.shape[0]:
        raise DataError(
            f"{name}: {wrist.shape[0]} wrist frames but {gripper.shape[0]} gripper values"
        )
    if not np.all(np.isfinite(gripper)):
        raise DataError(f"{name}: gripper contains NaN/Inf")
    if gripper.min() < -0.05 or gripper.max() > 1.05:
        raise DataError(
            f"{name}: gripper positions must lie in [0, 1] (0 open, 1 closed); got range "
            f"[{gripper.min():.3g}, {gripper.max():.3g}] (normalize by the gripper's max opening)"
        )
    if not np.isfinite(fps) or fps <= 0:
        raise DataError(f"{name}: fps must be positive; got {fps}")
    return {"wrist": wrist, "gripper": np.clip(gripper, 0.0, 1.0), "fps": fps}


def _as_mapping(record: Any) -> tuple[Mapping[str, Any], float | None]:
    """A recording's per-frame arrays as a mapping, and its fps if it carries one."""
    frames = getattr(record, "frames", None)
    if isinstance(frames, Mapping):  # assistron.recording.Episode
        fps = getattr(record, "fps", None)
        return frames, None if fps is None else float(fps)
    if isinstance(record, Mapping):
        fps = record.get("fps")
        return record, None if fps is None else float(fps)
    raise DataError(
        f"expected a recorded episode (mapping or assistron.recording.Episode); got "
        f"{type(record).__name__}"
    )


def from_recording(
    record: Any,
    fps: float | None = None,
    gripper_key: str | None = None,
    image_size: int | None = None,
) -> dict[str, Any]:
    """Adapt one recorded episode (``assistron.recording.Episode`` or a LeRobot-like dict)
    to the detector protocol. The gripper comes from ``gripper_key`` when given, else the first
    gripper key found, else the last dim of ``observation.state``; channel-first frames are
    transposed; with ``image_size`` the frames are resized on load (saves memory)."""
    rec, rec_fps = _as_mapping(record)
    wrist = next((rec[k] for k in WRIST_KEYS if k in rec), None)
    if wrist is None:
        cands = [k for k in rec if "wrist" in k and "image" in k]
        if len(cands) == 1:
            wrist = rec[cands[0]]
    if wrist is None:
        raise DataError(
            f"recording has no wrist images (keys: {sorted(rec)}); expected one of {WRIST_KEYS}"
        )
    wrist = np.asarray(wrist)
    if wrist.ndim == 4 and wrist.shape[1] == 3 and wrist.shape[-1] != 3:
        wrist = wrist.transpose(0, 2, 3, 1)
    if wrist.dtype != np.uint8 and np.issubdtype(wrist.dtype, np.floating) and wrist.max() <= 1.0:
        wrist = (wrist * 255.0).round().astype(np.uint8)
    if gripper_key is not None:
        if gripper_key not in rec:
            raise DataError(f"recording has no {gripper_key!r} (keys: {sorted(rec)})")
        gripper = rec[gripper_key]
    else:
        gripper = next((rec[k] for k in GRIPPER_KEYS if k in rec), None)
        if gripper is None and "observation.state" in rec:
            gripper = np.asarray(rec["observation.state"])[..., -1]
    if gripper is None:
        raise DataError(
            f"recording has no gripper state (keys: {sorted(rec)}); expected one of "
            f"{GRIPPER_KEYS} or 'observation.state' with the gripper as last dim"
        )
    gripper = np.asarray(gripper, dtype=np.float64)
    if gripper.ndim > 1:
        gripper = gripper[..., -1] if gripper.shape[-1] > 1 else gripper.reshape(-1)
    rate = fps if fps is not None else rec_fps
    if rate is None:
        raise DataError("recording has no 'fps'; pass fps=... (the recording's frame rate)")
    ep = validate_episode({"wrist": wrist, "gripper": gripper, "fps": float(rate)}, "recording")
    if image_size is not None and ep["wrist"].shape[1:3] != (image_size, image_size):
        ep["wrist"] = resize_frames(ep["wrist"], image_size).permute(0, 2, 3, 1).numpy()
    return ep


def load_recorded_episodes(
    root: str | Path,
    indices: Sequence[int] | None = None,
    gripper_key: str | None = None,
    image_size: int | None = None,
    progress: bool = False,
) -> list[dict[str, Any]]:
    """Load (wrist frames, gripper, fps; plus index, task, extras) of episodes written by
    ``assistron.recording``; only the wrist video and gripper columns are decoded. For
    scripted-expert data pass ``gripper_key="action"`` (the commanded gripper): the measured
    closure of a large grasped object may never cross 0.5."""
    root = Path(root)
    if not root.exists():
        raise MissingFileError(
            f"no recording at {root}; record episodes first (e.g. `assistron sim expert`)"
        )
    try:
        from assistron.recording import EpisodeReader
    except ImportError as exc:  # pragma: no cover - depends on the sim package
        raise DataError(
            "assistron.recording is not available; pass episodes as dicts with 'wrist', "
            "'gripper', 'fps' instead"
        ) from exc
    from tqdm.auto import tqdm

    reader = EpisodeReader(root)
    n = reader.num_episodes
    if n == 0:
        raise DataError(f"{root} holds no committed episodes; record some first")
    idx = list(range(n)) if indices is None else [int(i) for i in indices]
    feats = set(reader.features)
    wrist = [k for k in WRIST_KEYS if k in feats][:1]
    if not wrist:
        raise DataError(f"{root} has no wrist camera feature (features: {sorted(feats)})")
    grip = [gripper_key] if gripper_key else [k for k in GRIPPER_KEYS if k in feats][:1]
    if not grip:
        grip = ["observation.state"]
    if grip[0] not in feats:
        raise DataError(f"{root} has no feature {grip[0]!r} (features: {sorted(feats)})")
    eps = []
    for i in tqdm(idx, desc="loading episodes", disable=not progress):
        rec = reader.load_episode(i, keys=wrist + grip)
        ep = from_recording(rec, fps=reader.fps, gripper_key=grip[0], image_size=image_size)
        ep.update(index=i, task=rec.task, extras=dict(rec.extras))
        eps.append(ep)
    partial = [
        e["index"]
        for e in eps
        if 0.05 < e["gripper"].max() < 0.5 and not label_episode(e["gripper"], e["fps"]).changes
    ]
    if partial:
        warnings.warn(
            f"{len(partial)} episode(s) (e.g. {partial[0]}) close the gripper only partly "
            f"({grip[0]!r} stays below 0.5), so they get no interaction labels; a grasped "
            "object may block the fingers: pass gripper_key='action' (--gripper-key action) "
            "to label from the commanded gripper",
            stacklevel=2,
        )
    return eps


def label_counts(
    episodes: Sequence[Mapping[str, Any]], label_config: LabelConfig | None = None
) -> dict[str, int]:
    """Frame / positive / negative counts of episodes from their labels alone (no images)."""
    c = Counter()
    for ep in episodes:
        lab = label_episode(np.asarray(ep["gripper"], np.float64), float(ep["fps"]), label_config)
        c["episodes"] += 1
        c["frames"] += lab.positive.size
        c["positives"] += lab.num_positive
        c["negatives"] += lab.num_negative
        c["frames_gripper_open"] += int(lab.gripper_open.sum())
        c["frames_gripper_closed"] += int((~lab.gripper_open).sum())
        c["positives_close"] += int((lab.anticipates == 1).sum())
        c["positives_open"] += int((lab.anticipates == 2).sum())
        c["gripper_changes"] += len(lab.changes)
    return dict(c)


def resize_frames(frames: np.ndarray | torch.Tensor, size: int, chunk: int = 256) -> torch.Tensor:
    """(T, H, W, 3) uint8 -> (T, 3, size, size) uint8, bilinear with antialiasing."""
    x = torch.as_tensor(np.asarray(frames)).permute(0, 3, 1, 2)
    if x.shape[-2:] == (size, size):
        return x.contiguous()
    out = []
    for i in range(0, x.shape[0], chunk):
        xf = x[i : i + chunk].float()
        y = torch.nn.functional.interpolate(
            xf, size=(size, size), mode="bilinear", antialias=True, align_corners=False
        )
        out.append(y.round().clamp(0, 255).to(torch.uint8))
    return torch.cat(out)


class WristFrameDataset(Dataset):
    """Labelled wrist frames from episodes, resized once to ``image_size``.

    ``subset`` selects the frames a detector sees: ``"close"`` = frames with the gripper open
    (close-detector), ``"open"`` = frames with the gripper closed (open-detector), ``"all"`` =
    every frame (unified detector); ``frame_stride`` keeps every n-th frame. Items are
    ``(image, label)``: image (3, S, S) uint8, or the output of ``transform`` (e.g.
    augmentations) when given; label 1 = interaction.
    """

    def __init__(
        self,
        episodes: Sequence[Mapping[str, Any]],
        image_size: int = 96,
        subset: Subset = "all",
        transform: Any = None,
        label_config: LabelConfig | None = None,
        episode_ids: Sequence[int] | None = None,
        frame_stride: int = 1,
    ) -> None:
        if frame_stride < 1:
            raise DataError(f"frame_stride must be >= 1; got {frame_stride}")
        if subset not in ("all", "close", "open"):
            raise DataError(f"subset must be 'all', 'close' or 'open'; got {subset!r}")
        if len(episodes) == 0:
            raise DataError("no episodes given: record or generate episodes first")
        ids = list(range(len(episodes))) if episode_ids is None else list(episode_ids)
        if len(ids) != len(episodes):
            raise DataError("episode_ids must have one id per episode")
        imgs, labels, open_, anti, ep_of, frame_of = [], [], [], [], [], []
        for eid, raw in zip(ids, episodes, strict=True):
            ep = validate_episode(raw, f"episode {eid}")
            lab = label_episode(ep["gripper"], ep["fps"], label_config)
            keep = np.ones(lab.positive.size, bool)
            if subset == "close":
                keep = lab.gripper_open
            elif subset == "open":
                keep = ~lab.gripper_open
            if frame_stride > 1:  # consecutive frames are near-duplicates: subsample for speed
                keep = keep & (np.arange(keep.size) % frame_stride == 0)
            sel = np.flatnonzero(keep)
            if sel.size == 0:
                continue
            imgs.append(resize_frames(ep["wrist"][sel], image_size))
            labels.append(lab.positive[sel])
            open_.append(lab.gripper_open[sel])
            anti.append(lab.anticipates[sel])
            ep_of.append(np.full(sel.size, eid))
            frame_of.append(sel)
        if not imgs:
            raise DataError(
                f"dataset is empty (subset={subset!r}): the episodes have no frames with the "
                "gripper " + ("open" if subset == "close" else "closed")
            )
        self.image_size = image_size
        self.subset = subset
        self.transform = transform
        self.images = torch.cat(imgs)
        self.labels = torch.as_tensor(np.concatenate(labels)).long()
        self.gripper_open = torch.as_tensor(np.concatenate(open_))
        self.anticipates = torch.as_tensor(np.concatenate(anti))
        self.episode = torch.as_tensor(np.concatenate(ep_of))
        self.frame = torch.as_tensor(np.concatenate(frame_of))

    def __len__(self) -> int:
        return int(self.labels.numel())

    def __getitem__(self, i: int) -> tuple[torch.Tensor, int]:
        img = self.images[i]
        if self.transform is not None:
            img = self.transform(img)
        return img, int(self.labels[i])

    def counts(self) -> dict[str, int]:
        """Frame / positive / negative counts (paper: 12,221 / 4,329 / 7,892)."""
        pos = int(self.labels.sum())
        c = Counter(self.anticipates.tolist())
        return {
            "frames": len(self),
            "positives": pos,
            "negatives": len(self) - pos,
            "episodes": int(torch.unique(self.episode).numel()),
            "frames_gripper_open": int(self.gripper_open.sum()),
            "frames_gripper_closed": int((~self.gripper_open).sum()),
            "positives_close": int(c.get(1, 0)),
            "positives_open": int(c.get(2, 0)),
        }

    def require_positives(self) -> None:
        """Raise if the dataset cannot train or evaluate a binary detector."""
        pos = int(self.labels.sum())
        if pos == 0 or pos == len(self):
            what = "no positive" if pos == 0 else "no negative"
            raise DataError(
                f"dataset (subset={self.subset!r}, {len(self)} frames) has {what} frames: "
                "positives are frames within 2 s before a gripper change, so record episodes "
                "that grasp and release (and that also move without interacting)"
            )
