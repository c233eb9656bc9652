"""ResNet-18 interaction detector (paper Sec. 3, Appendix "Implementation Details of Interaction
Detector"): labels from gripper changes, wrist-frame data, dual detectors, training, evaluation.

Names are imported lazily so that ``import assistron.detector`` (e.g. by the CLI) stays cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS: dict[str, str] = {
    "LabelConfig": "labels",
    "EpisodeLabels": "labels",
    "label_episode": "labels",
    "gripper_states": "labels",
    "split_episodes": "labels",
    "window_frames": "labels",
    "WristFrameDataset": "data",
    "from_recording": "data",
    "load_recorded_episodes": "data",
    "label_counts": "data",
    "validate_episode": "data",
    "DetectorConfig": "model",
    "InteractionNet": "model",
    "InteractionDetector": "model",
    "load_imagenet_weights": "model",
    "load_shipped_detector": "model",
    "TrainConfig": "train",
    "train_detector": "train",
    "build_augmentation": "train",
    "average_precision": "evaluate",
    "evaluate_detector": "evaluate",
    "plot_episode": "evaluate",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
