"""ResNet-18 interaction detector (paper Sec. 3 and Appendix "Implementation Details of
Interaction Detector").

``p_it = softmax(f_theta(I_wrist))[positive]`` with a torchvision ResNet-18 whose final fc has 2
outputs. Unlike the authors' code, ImageNet mean/std normalization is applied (inside the module,
so callers pass uint8 0..255 or float 0..1 images of any size; they are resized to
``image_size``). :class:`InteractionDetector` holds the paper's dual detectors (a close-detector
used while the gripper is open, an open-detector used while it is closed) or one unified model
(the ablation), and saves both in one small fp16 file.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from torch import nn

from assistron.errors import ConfigError, MissingFileError
from assistron.util.weights import read_torch_file

IMAGENET_MEAN: tuple[float, float, float] = (0.485, 0.456, 0.406)
IMAGENET_STD: tuple[float, float, float] = (0.229, 0.224, 0.225)
FORMAT_VERSION = 1
Variant = Literal["dual", "unified"]


@dataclass
class DetectorConfig:
    """Model configuration. The paper uses 224 x 224; 96 is this package's CPU default
    (its cost: docs/architecture.md, "Detector")."""

    image_size: int = 96
    mean: tuple[float, float, float] = IMAGENET_MEAN
    std: tuple[float, float, float] = IMAGENET_STD
    variant: Variant = "dual"
    num_classes: int = 2
    version: int = FORMAT_VERSION
    meta: dict[str, Any] = field(default_factory=dict)


class InteractionNet(nn.Module):
    """ResNet-18 with a 2-class head and built-in resize + ImageNet normalization."""

    def __init__(
        self,
        image_size: int = 96,
        mean: tuple[float, float, float] = IMAGENET_MEAN,
        std: tuple[float, float, float] = IMAGENET_STD,
    ) -> None:
        super().__init__()
        from torchvision.models import resnet18

        self.image_size = int(image_size)
        net = resnet18(weights=None)
        net.fc = nn.Linear(net.fc.in_features, 2)
        self.backbone = net
        self.register_buffer("mean", torch.tensor(mean).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(std).view(1, 3, 1, 1), persistent=False)

    def preprocess(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) uint8 0..255 or float 0..1 -> normalized float at ``image_size``."""
        if x.ndim != 4 or x.shape[1] != 3:
            raise ValueError(
                f"expected images of shape (B, 3, H, W); got {tuple(x.shape)} "
                "(use InteractionDetector.predict for (H, W, 3) numpy images)"
            )
        if x.dtype == torch.uint8:
            x = x.float() / 255.0
        elif not torch.is_floating_point(x):
            raise ValueError(f"images must be uint8 (0..255) or float (0..1); got {x.dtype}")
        x = x.to(self.mean.dtype)
        if x.shape[-2:] != (self.image_size, self.image_size):
            x = nn.functional.interpolate(
                x, size=(self.image_size, self.image_size), mode="bilinear", antialias=True
            )
        return (x - self.mean) / self.std

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Logits (B, 2); class 1 = interaction."""
        return self.backbone(self.preprocess(x))

    @torch.no_grad()
    def p_it(self, x: torch.Tensor) -> torch.Tensor:
        """Interaction confidence: softmax probability of the positive class, (B,)."""
        return torch.softmax(self.forward(x), dim=-1)[:, 1]


@functools.lru_cache(maxsize=1)
def _resnet18_shapes() -> dict[str, tuple[int, ...]]:
    return {k: tuple(v.shape) for k, v in InteractionNet().backbone.state_dict().items()}


MAX_IMAGE_SIZE = 1024
"""Largest ``image_size`` a detector file may declare (the paper uses 224)."""


def _read_weights(path: Path, fix: str) -> Any:
    """:func:`assistron.util.weights.read_torch_file` for a detector weights file."""
    return read_torch_file(path, fix, what="weights file")


def _check_tensors(state: Any, source: str) -> dict[str, torch.Tensor]:
    """``state`` as a dict of named, dense, finite tensors (ConfigError otherwise)."""
    if not isinstance(state, Mapping):
        raise ConfigError(f"{source}: expected a ResNet-18 state_dict; got {type(state).__name__}")
    out = {}
    for k, v in state.items():
        if not isinstance(k, str):
            raise ConfigError(f"{source}: state_dict keys must be strings; got {k!r}")
        if not isinstance(v, torch.Tensor) or v.layout != torch.strided:
            raise ConfigError(f"{source}: {k!r} is a {type(v).__name__}, not a dense tensor")
        if v.is_floating_point() and not bool(torch.isfinite(v).all()):
            raise ConfigError(f"{source}: {k!r} contains NaN or Inf; the weights are corrupt")
        out[k] = v
    return out


def _config_from_file(raw: Any, source: str) -> DetectorConfig:
    """A :class:`DetectorConfig` from a detector file's ``config`` dict, every value checked."""
    if not isinstance(raw, Mapping):
        raise ConfigError(f"{source}: 'config' must be a dict; got {type(raw).__name__}")
    known = {f.name for f in fields(DetectorConfig)}
    unknown = [k for k in raw if k not in known]
    if unknown:
        raise ConfigError(
            f"{source}: unknown detector config keys {unknown!r}; written by a newer assistron? "
            "upgrade assistron or re-train"
        )
    cfg = dict(raw)
    version = cfg.get("version", 0)
    if isinstance(version, bool) or not isinstance(version, int) or version < 0:
        raise ConfigError(f"{source}: invalid format version {version!r}")
    if version > FORMAT_VERSION:
        raise ConfigError(
            f"{source} has format version {version} > {FORMAT_VERSION}; upgrade assistron"
        )
    size = cfg.get("image_size", DetectorConfig.image_size)
    if isinstance(size, bool) or not isinstance(size, int) or not 8 <= size <= MAX_IMAGE_SIZE:
        raise ConfigError(f"{source}: image_size must be an integer in 8..{MAX_IMAGE_SIZE}")
    for key, positive in (("mean", False), ("std", True)):
        v = cfg.get(key, IMAGENET_MEAN if key == "mean" else IMAGENET_STD)
        ok = isinstance(v, list | tuple) and len(v) == 3
        ok = ok and all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)
        ok = ok and all(math.isfinite(x) and (x > 0 or not positive) for x in v)
        if not ok:
            need = "positive finite" if positive else "finite"
            raise ConfigError(f"{source}: {key} must be 3 {need} numbers; got {v!r}")
        cfg[key] = tuple(float(x) for x in v)
    variant = cfg.get("variant", "dual")
    if not isinstance(variant, str) or variant not in ("dual", "unified"):
        raise ConfigError(f"{source}: variant must be 'dual' or 'unified'; got {variant!r}")
    classes = cfg.get("num_classes", 2)
    if type(classes) is not int or classes != 2:
        raise ConfigError(f"{source}: num_classes must be 2; got {classes!r}")
    if not isinstance(cfg.get("meta", {}), Mapping):
        raise ConfigError(f"{source}: meta must be a dict")
    cfg["version"] = FORMAT_VERSION
    return DetectorConfig(**cfg)


def _check_resnet18(state: Mapping[str, torch.Tensor], fc_out: int | None, source: str) -> None:
    ref = _resnet18_shapes()
    fc = state.get("fc.weight")
    fc_shape = None if fc is None else tuple(fc.shape)
    want_fc = None if fc_out is None else (fc_out, 512)
    missing = [k for k in ref if not k.startswith("fc.") and k not in state]
    wrong = [
        k for k in ref if not k.startswith("fc.") and k in state and tuple(state[k].shape) != ref[k]
    ]
    bias = state.get("fc.bias")
    bad_fc = want_fc is not None and (
        fc_shape != want_fc or bias is None or tuple(bias.shape) != (fc_out,)
    )
    extra = [k for k in state if k not in ref and not k.endswith("num_batches_tracked")]
    if missing or wrong or bad_fc or extra:
        detail = []
        if extra:
            detail.append(f"{len(extra)} unexpected keys (e.g. {extra[0]!r})")
        if bad_fc:
            b = None if bias is None else tuple(bias.shape)
            detail.append(f"fc.weight of shape {fc_shape}, fc.bias of shape {b}")
        if missing:
            detail.append(f"{len(missing)} missing keys (e.g. {missing[0]!r})")
        if wrong:
            k = wrong[0]
            detail.append(f"{k} of shape {tuple(state[k].shape)} (want {ref[k]})")
        fc_txt = "any fc" if fc_out is None else f"fc of shape ({fc_out}, 512)"
        raise ConfigError(
            f"{source}: expected a ResNet-18 state_dict with {fc_txt}; got "
            + "; ".join(detail)
            + " (is this a torchvision resnet18 file?)"
        )


def _strip_prefixes(state: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    out = {}
    for k, v in state.items():
        if not isinstance(k, str):
            raise ConfigError(f"state_dict keys must be strings; got {k!r}")
        for p in ("module.", "backbone.", "model."):
            if k.startswith(p):
                k = k[len(p) :]
        out[k] = v
    return out


def load_imagenet_weights(model: InteractionNet, path: str | Path) -> InteractionNet:
    """Initialize the backbone from a local torchvision ResNet-18 ImageNet ``state_dict`` file
    (e.g. ``resnet18-f37072fd.pth``); the 2-class fc keeps its fresh initialization. Nothing is
    downloaded."""
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(
            f"no weights file at {path}; pass a local torchvision resnet18 state_dict (.pth)"
        )
    fix = "pass a torchvision resnet18 state_dict saved with torch.save"
    state = _read_weights(path, fix)
    if isinstance(state, Mapping) and "state_dict" in state:
        state = state["state_dict"]
    state = _strip_prefixes(_check_tensors(state, str(path)))
    _check_resnet18(state, None, str(path))
    body = {k: v for k, v in state.items() if not k.startswith("fc.")}
    model.backbone.load_state_dict(body, strict=False)
    return model


def load_net_state(model: InteractionNet, state: Mapping[str, torch.Tensor], source: str) -> None:
    """Load a 2-class detector state_dict (fp16 or fp32) with a clear error on mismatch.

    Raises:
        ConfigError: not a dict of dense finite tensors of the ResNet-18 shapes (a ValueError).
    """
    state = _strip_prefixes(_check_tensors(state, source))
    _check_resnet18(state, 2, source)
    ref = model.backbone.state_dict()
    for k, v in state.items():
        if ref[k].is_floating_point() and not v.is_floating_point():
            raise ConfigError(f"{source}: {k!r} is {v.dtype}, a weight must be a float tensor")
    try:
        model.backbone.load_state_dict({k: v.to(ref[k].dtype) for k, v in state.items()})
    except RuntimeError as exc:  # defensive: _check_resnet18 should have caught it
        raise ConfigError(f"{source}: {str(exc).splitlines()[0]}") from exc


def _to_batch(images: np.ndarray | torch.Tensor) -> torch.Tensor:
    """uint8 (H, W, 3) or (B, H, W, 3) numpy / tensor -> (B, 3, H, W) uint8 tensor."""
    x = torch.as_tensor(np.asarray(images)) if isinstance(images, np.ndarray) else images
    if not isinstance(x, torch.Tensor):
        raise ValueError(f"expected a uint8 image array; got {type(images).__name__}")
    if x.dtype != torch.uint8:
        raise ValueError(
            f"wrist images must be uint8 (H, W, 3) or (B, H, W, 3); got dtype {x.dtype} "
            "(convert with (img * 255).round().astype(np.uint8))"
        )
    if x.ndim == 3:
        x = x.unsqueeze(0)
    if x.ndim != 4 or x.shape[-1] != 3 or x.shape[1] < 8 or x.shape[2] < 8:
        raise ValueError(
            f"wrist images must have shape (H, W, 3) or (B, H, W, 3) with H, W >= 8; "
            f"got {tuple(x.shape)}"
        )
    return x.permute(0, 3, 1, 2).contiguous()


class InteractionDetector:
    """Dual (paper) or unified interaction detector.

    Dual: ``close`` net while the gripper is open (anticipates a grasp), ``open`` net while it
    is closed (anticipates a release). Unified: one net for both states (the ablation).
    """

    def __init__(
        self,
        config: DetectorConfig | None = None,
        nets: Mapping[str, InteractionNet] | None = None,
    ) -> None:
        self.config = config or DetectorConfig()
        if self.config.variant not in ("dual", "unified"):
            raise ConfigError(f"variant must be 'dual' or 'unified'; got {self.config.variant!r}")
        names = self.net_names()
        if nets is None:
            nets = {n: self._new_net() for n in names}
        if set(nets) != set(names):
            raise ValueError(f"{self.config.variant} detector needs nets {names}; got {list(nets)}")
        # channels-last convolutions, for CPUs without a fast NCHW path (docs/architecture.md,
        # "Detector"); the same results to float rounding
        self.nets: dict[str, InteractionNet] = {
            n: nets[n].eval().to(memory_format=torch.channels_last) for n in names
        }

    @property
    def image_inputs(self) -> dict[str, int]:
        """What it reads: the wrist camera, at ``image_size`` pixels (other sizes are resized)."""
        return {"wrist_image": int(self.config.image_size)}

    def net_names(self) -> tuple[str, ...]:
        return ("close", "open") if self.config.variant == "dual" else ("unified",)

    def _new_net(self) -> InteractionNet:
        c = self.config
        return InteractionNet(c.image_size, c.mean, c.std)

    def net_for(self, gripper_open: bool) -> InteractionNet:
        """The net that handles a frame with this gripper state."""
        if self.config.variant == "unified":
            return self.nets["unified"]
        return self.nets["close" if gripper_open else "open"]

    @torch.no_grad()
    def predict(
        self,
        wrist_image: np.ndarray | torch.Tensor,
        gripper_open: bool | np.ndarray | list[bool],
    ) -> float | np.ndarray:
        """``p_it`` for one uint8 (H, W, 3) image (float) or a (B, H, W, 3) batch (array (B,)).
        ``gripper_open`` is one bool for all, or one bool per image (routed per image)."""
        single = np.asarray(wrist_image).ndim == 3
        x = _to_batch(wrist_image)
        g = np.asarray(gripper_open, dtype=bool).reshape(-1)
        if g.size not in (1, x.shape[0]):
            raise ValueError(
                f"gripper_open must be one bool or one per image ({x.shape[0]}); got {g.size}"
            )
        g = np.broadcast_to(g, (x.shape[0],))
        out = np.empty(x.shape[0], dtype=np.float32)
        for state in (True, False):
            idx = np.flatnonzero(g == state)
            if idx.size:
                out[idx] = self.net_for(state).p_it(x[torch.as_tensor(idx)]).numpy()
        return float(out[0]) if single else out

    def __call__(self, wrist_image: np.ndarray, gripper_open: bool) -> float | np.ndarray:
        return self.predict(wrist_image, gripper_open)

    def save(self, path: str | Path) -> Path:
        """Both nets (fp16 state dicts, standard contiguous layout whatever the nets' memory
        format) and the config in one file."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        blob = {
            "format": "assistron.detector",
            "config": asdict(self.config),
            "nets": {
                n: {
                    k: (v.detach().half() if v.is_floating_point() else v.detach()).contiguous()
                    for k, v in net.backbone.state_dict().items()
                }
                for n, net in self.nets.items()
            },
        }
        torch.save(blob, path)
        return path

    @classmethod
    def load(cls, path: str | Path) -> InteractionDetector:
        """Load a file written by :meth:`save`.

        Read with ``torch.load(weights_only=True)`` (never runs code from the file); the config
        and every net are checked (shapes, finiteness) before use.

        Raises:
            MissingFileError: no file at ``path``.
            ConfigError: a corrupt, truncated, foreign or inconsistent file (a ValueError).
        """
        path = Path(path)
        if not path.is_file():
            raise MissingFileError(
                f"no detector file at {path}; train one with `assistron detector train`"
            )
        fix = "re-train it with `assistron detector train` or use the shipped weights"
        blob = _read_weights(path, fix)
        fmt = blob.get("format") if isinstance(blob, Mapping) else None
        if not isinstance(fmt, str) or fmt != "assistron.detector":
            raise ConfigError(
                f"{path} is not an assistron detector file (written by InteractionDetector.save); "
                "for ImageNet backbone weights use --weights / load_imagenet_weights"
            )
        for key in ("config", "nets"):
            if key not in blob:
                raise ConfigError(f"{path} lacks {key!r} (incomplete detector file); {fix}")
        config = _config_from_file(blob["config"], str(path))
        nets = blob["nets"]
        if not isinstance(nets, Mapping):
            raise ConfigError(f"{path}: 'nets' must be a dict of state_dicts; {fix}")
        names = ("close", "open") if config.variant == "dual" else ("unified",)
        for n in names:
            if n not in nets:
                raise ConfigError(f"{path}: missing net {n!r} for a {config.variant} detector")
            _check_resnet18(
                _strip_prefixes(_check_tensors(nets[n], f"{path} [{n}]")), 2, f"{path} [{n}]"
            )
        det = cls(config)
        for n in det.net_names():
            load_net_state(det.nets[n], nets[n], f"{path} [{n}]")
        return det


SHIPPED_WEIGHTS = Path(__file__).with_name("weights") / "dual_96.pt"


def load_shipped_detector(path: str | Path | None = None) -> InteractionDetector:
    """The dual detector shipped with the package (trained on simulated expert episodes of
    ``assistron.sim``; see ``benchmarks/results/detector.json``), or the file at ``path``."""
    p = Path(path) if path is not None else SHIPPED_WEIGHTS
    if not p.is_file():
        raise MissingFileError(
            f"no detector weights at {p}; train them with `assistron detector train "
            "--episodes ROOT --out PATH` (or `python benchmarks/detector.py --save-dual PATH`)"
        )
    return InteractionDetector.load(p)
