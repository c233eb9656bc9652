"""Training of the interaction detectors (paper Appendix: AdamW, lr 1e-4, weight decay 1e-4,
batch 32, 10 epochs; colour jitter, crop-and-scale, blur, sensor noise and partial occlusion)."""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn
from torch.utils.data import DataLoader

from assistron.detector.data import WristFrameDataset
from assistron.detector.labels import LabelConfig
from assistron.detector.model import (
    DetectorConfig,
    InteractionDetector,
    InteractionNet,
    Variant,
    load_imagenet_weights,
)
from assistron.errors import ConfigError


@dataclass
class TrainConfig:
    """Optimisation settings; defaults are the paper's (image size: see DetectorConfig)."""

    lr: float = 1e-4
    weight_decay: float = 1e-4
    batch_size: int = 32
    epochs: int = 10
    image_size: int = 96
    augment: bool = True
    frame_stride: int = 1  # train on every n-th frame (15 fps frames are near-duplicates)
    seed: int = 0
    num_threads: int | None = None  # torch.set_num_threads; None leaves it as is
    max_steps: int | None = None  # stop each net after this many steps (tests, smoke runs)
    imagenet_weights: str | None = None  # local torchvision resnet18 state_dict file

    def __post_init__(self) -> None:
        if self.lr <= 0 or self.batch_size < 1 or self.epochs < 1 or self.image_size < 32:
            raise ConfigError(
                "need lr > 0, batch_size >= 1, epochs >= 1 and image_size >= 32; got "
                f"lr={self.lr}, batch_size={self.batch_size}, epochs={self.epochs}, "
                f"image_size={self.image_size}"
            )


class SensorNoise(nn.Module):
    """Additive Gaussian pixel noise with a random sigma per image (sensor-noise simulation)."""

    def __init__(self, sigma: tuple[float, float] = (0.0, 0.05)) -> None:
        super().__init__()
        self.sigma = sigma

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        s = float(torch.empty(()).uniform_(*self.sigma))
        return (x + s * torch.randn_like(x)).clamp(0.0, 1.0)


def build_augmentation(image_size: int) -> Callable[[torch.Tensor], torch.Tensor]:
    """uint8 (3, H, W) -> augmented float (3, S, S) in 0..1 (torchvision.transforms.v2)."""
    from torchvision.transforms import v2

    return v2.Compose(
        [
            v2.RandomResizedCrop(image_size, scale=(0.7, 1.0), ratio=(0.85, 1.18), antialias=True),
            v2.ColorJitter(brightness=0.3, contrast=0.3, saturation=0.3, hue=0.03),
            v2.ToDtype(torch.float32, scale=True),
            v2.RandomApply([v2.GaussianBlur(5, sigma=(0.1, 1.5))], p=0.3),
            v2.RandomApply([SensorNoise((0.0, 0.05))], p=0.5),
            v2.RandomErasing(p=0.3, scale=(0.02, 0.12), ratio=(0.3, 3.3), value=0.0),
        ]
    )


def seed_everything(seed: int) -> torch.Generator:
    """Seed torch (augmentations, init); returns a generator for the loader's shuffling."""
    torch.manual_seed(seed)
    return torch.Generator().manual_seed(seed)


def train_net(
    dataset: WristFrameDataset,
    config: TrainConfig,
    name: str = "net",
    log: Callable[[dict[str, Any]], None] | None = None,
    progress: bool = True,
) -> tuple[InteractionNet, list[dict[str, Any]]]:
    """Train one 2-class ResNet-18 on ``dataset`` (cross-entropy, AdamW)."""
    from tqdm.auto import tqdm

    dataset.require_positives()
    if config.num_threads:
        torch.set_num_threads(config.num_threads)
    gen = seed_everything(config.seed)
    net = InteractionNet(config.image_size)
    if config.imagenet_weights:
        load_imagenet_weights(net, config.imagenet_weights)
    dataset.transform = build_augmentation(config.image_size) if config.augment else None
    loader = DataLoader(
        dataset, batch_size=config.batch_size, shuffle=True, generator=gen, drop_last=False
    )
    opt = torch.optim.AdamW(net.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    loss_fn = nn.CrossEntropyLoss()
    history: list[dict[str, Any]] = []
    step = 0
    for epoch in range(config.epochs):
        net.train()
        t0 = time.perf_counter()
        tot_loss, tot_ok, tot_n = 0.0, 0, 0
        bar = tqdm(loader, desc=f"{name} epoch {epoch + 1}/{config.epochs}", disable=not progress)
        for x, y in bar:
            logits = net(x)
            loss = loss_fn(logits, y)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            tot_loss += float(loss.detach()) * y.numel()
            tot_ok += int((logits.argmax(-1) == y).sum())
            tot_n += y.numel()
            step += 1
            bar.set_postfix(loss=f"{tot_loss / tot_n:.3f}", acc=f"{tot_ok / tot_n:.3f}")
            if config.max_steps is not None and step >= config.max_steps:
                break
        rec = {
            "net": name,
            "epoch": epoch + 1,
            "steps": step,
            "loss": tot_loss / max(tot_n, 1),
            "train_acc": tot_ok / max(tot_n, 1),
            "seconds": time.perf_counter() - t0,
        }
        history.append(rec)
        if log is not None:
            log(rec)
        if config.max_steps is not None and step >= config.max_steps:
            break
    dataset.transform = None
    return net.eval(), history


def train_detector(
    episodes: Sequence[Mapping[str, Any]],
    config: TrainConfig | None = None,
    variant: Variant = "dual",
    log_path: str | Path | None = None,
    progress: bool = True,
    label_config: LabelConfig | None = None,
    meta: Mapping[str, Any] | None = None,
) -> tuple[InteractionDetector, dict[str, Any]]:
    """Train a dual (close + open nets) or unified detector on training episodes.

    Returns the detector and a report with the config, dataset counts and per-epoch history;
    each epoch record is also appended as one JSON line to ``log_path`` when given.
    """
    cfg = config or TrainConfig()
    if variant not in ("dual", "unified"):
        raise ConfigError(f"variant must be 'dual' or 'unified'; got {variant!r}")
    log_file = Path(log_path) if log_path is not None else None
    if log_file is not None:
        log_file.parent.mkdir(parents=True, exist_ok=True)

    def log(rec: dict[str, Any]) -> None:
        if log_file is not None:
            with log_file.open("a") as f:
                f.write(json.dumps({"variant": variant, "augment": cfg.augment, **rec}) + "\n")

    subsets = {"close": "close", "open": "open"} if variant == "dual" else {"unified": "all"}
    # build and check every dataset before any training starts
    datasets = {
        name: WristFrameDataset(
            episodes,
            cfg.image_size,
            subset,  # type: ignore[arg-type]
            label_config=label_config,
            frame_stride=cfg.frame_stride,
        )
        for name, subset in subsets.items()
    }
    for ds in datasets.values():
        ds.require_positives()
    nets, report = {}, {"variant": variant, "config": asdict(cfg), "data": {}, "history": []}
    t0 = time.perf_counter()
    for name, ds in datasets.items():
        report["data"][name] = ds.counts()
        nets[name], hist = train_net(ds, cfg, name, log, progress)
        report["history"].extend(hist)
    report["train_seconds"] = time.perf_counter() - t0
    det_meta = {"augment": cfg.augment, "train_counts": report["data"], **(meta or {})}
    det = InteractionDetector(
        DetectorConfig(image_size=cfg.image_size, variant=variant, meta=det_meta), nets
    )
    return det, report
