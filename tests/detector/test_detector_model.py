"""ResNet-18 detector: shapes, normalization, p_it, dual routing, save/load, weight files."""

from __future__ import annotations

import contextlib
import pickle
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from assistron.detector.model import (
    IMAGENET_MEAN,
    DetectorConfig,
    InteractionDetector,
    InteractionNet,
    load_imagenet_weights,
    load_net_state,
)
from assistron.errors import ConfigError, MissingFileError
from loop_helpers import UnsafePickle


def constant_net(p_positive: float, size: int = 32) -> InteractionNet:
    """A net whose p_it is ~p_positive for every image (zero fc weights, biased fc)."""
    net = InteractionNet(size)
    with torch.no_grad():
        net.backbone.fc.weight.zero_()
        logit = float(np.log(p_positive / (1 - p_positive)))
        net.backbone.fc.bias.copy_(torch.tensor([0.0, logit]))
    return net.eval()


def test_shapes_and_p_it_range() -> None:
    net = InteractionNet(32).eval()
    x = torch.randint(0, 256, (5, 3, 48, 40), dtype=torch.uint8)  # resized inside
    assert net(x).shape == (5, 2)
    p = net.p_it(x)
    assert p.shape == (5,) and torch.all((p >= 0) & (p <= 1))
    # uint8 0..255 and float 0..1 inputs are the same image
    torch.testing.assert_close(net.p_it(x.float() / 255.0), p)


def test_normalization_is_imagenet_mean_std() -> None:
    net = InteractionNet(32)
    mean_img = torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1).expand(2, 3, 32, 32)
    assert net.preprocess(mean_img).abs().max() < 1e-6
    white = net.preprocess(torch.full((1, 3, 32, 32), 255, dtype=torch.uint8))
    torch.testing.assert_close(white[0, :, 0, 0], (1 - net.mean.view(3)) / net.std.view(3))
    assert net.preprocess(torch.zeros(1, 3, 64, 64)).shape == (1, 3, 32, 32)


def test_dual_routing_by_gripper_state() -> None:
    det = InteractionDetector(
        DetectorConfig(image_size=32), {"close": constant_net(0.9), "open": constant_net(0.1)}
    )
    img = np.zeros((40, 40, 3), np.uint8)
    assert det.predict(img, gripper_open=True) == pytest.approx(0.9, abs=1e-4)
    assert det.predict(img, gripper_open=False) == pytest.approx(0.1, abs=1e-4)
    batch = np.zeros((4, 40, 40, 3), np.uint8)
    p = det.predict(batch, np.array([True, False, False, True]))
    np.testing.assert_allclose(p, [0.9, 0.1, 0.1, 0.9], atol=1e-4)
    assert isinstance(det.predict(img, True), float)
    uni = InteractionDetector(
        DetectorConfig(image_size=32, variant="unified"), {"unified": constant_net(0.7)}
    )
    assert uni.net_for(True) is uni.net_for(False)
    np.testing.assert_allclose(uni.predict(batch, [True, False, True, False]), 0.7, atol=1e-4)


def test_predict_rejects_bad_images() -> None:
    det = InteractionDetector(DetectorConfig(image_size=32))
    with pytest.raises(ValueError, match="uint8"):
        det.predict(np.zeros((32, 32, 3), np.float32), True)
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        det.predict(np.zeros((32, 32), np.uint8), True)
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        det.predict(np.zeros((32, 32, 4), np.uint8), True)
    with pytest.raises(ValueError, match="one per image"):
        det.predict(np.zeros((3, 32, 32, 3), np.uint8), [True, False])
    with pytest.raises(ValueError, match=r"\(B, 3, H, W\)"):
        det.nets["close"](torch.zeros(1, 32, 32, 3))


def test_save_load_round_trip(tmp_path: Path) -> None:
    torch.manual_seed(0)
    cfg = DetectorConfig(image_size=32, meta={"split": {"test_ids": [1, 4]}})
    det = InteractionDetector(cfg)
    imgs = np.random.default_rng(0).integers(0, 256, (6, 32, 32, 3), dtype=np.uint8)
    gates = np.array([True, False] * 3)
    path = det.save(tmp_path / "det.pt")
    blob = torch.load(path, weights_only=True)
    assert blob["nets"]["close"]["conv1.weight"].dtype == torch.float16
    # the nets run channels-last; the file holds the standard layout (any loader can view it)
    assert all(t.is_contiguous() for t in blob["nets"]["close"].values())
    assert blob["config"]["mean"] and blob["config"]["version"] == 1
    loaded = InteractionDetector.load(path)
    assert loaded.config.image_size == 32 and loaded.config.variant == "dual"
    assert loaded.config.meta["split"]["test_ids"] == [1, 4]
    # fp16 storage: the fp32 model is only approximately recovered; round the original alike
    for net in det.nets.values():
        for t in net.backbone.state_dict().values():
            if t.is_floating_point():
                t.copy_(t.half().float())
    np.testing.assert_allclose(loaded.predict(imgs, gates), det.predict(imgs, gates), atol=1e-5)


def test_wrong_architecture_gives_clear_error(tmp_path: Path) -> None:
    from torchvision.models import resnet18

    net = InteractionNet(32)
    imagenet_like = resnet18(weights=None).state_dict()  # fc (1000, 512)
    with pytest.raises(ValueError, match=r"fc of shape \(2, 512\); got fc.weight of shape"):
        load_net_state(net, imagenet_like, "x")
    with pytest.raises(ValueError, match="expected a ResNet-18 state_dict"):
        load_net_state(net, torch.nn.Linear(3, 2).state_dict(), "x")
    # a detector file of another architecture
    bad = tmp_path / "bad.pt"
    det = InteractionDetector(DetectorConfig(image_size=32))
    det.save(bad)
    blob = torch.load(bad, weights_only=True)
    blob["nets"]["open"] = torch.nn.Conv2d(3, 8, 3).state_dict()
    torch.save(blob, bad)
    with pytest.raises(ValueError, match=r"\[open\]: expected a ResNet-18"):
        InteractionDetector.load(bad)
    plain = tmp_path / "plain.pt"
    torch.save(imagenet_like, plain)
    with pytest.raises(ValueError, match="not an assistron detector file"):
        InteractionDetector.load(plain)
    with pytest.raises(FileNotFoundError, match="detector train"):
        InteractionDetector.load(tmp_path / "missing.pt")


def test_load_imagenet_weights(tmp_path: Path) -> None:
    from torchvision.models import resnet18, resnet34

    src = resnet18(weights=None)
    path = tmp_path / "resnet18.pth"
    torch.save(src.state_dict(), path)
    net = load_imagenet_weights(InteractionNet(32), path)
    torch.testing.assert_close(net.backbone.conv1.weight, src.conv1.weight)
    assert net.backbone.fc.weight.shape == (2, 512)
    other = tmp_path / "resnet34.pth"
    torch.save(resnet34(weights=None).state_dict(), other)
    with pytest.raises(ValueError, match="expected a ResNet-18 state_dict"):
        load_imagenet_weights(InteractionNet(32), other)
    with pytest.raises(FileNotFoundError, match="resnet18"):
        load_imagenet_weights(InteractionNet(32), tmp_path / "nope.pth")


def test_shipped_detector_or_clear_error(tmp_path: Path) -> None:
    from assistron.detector.model import SHIPPED_WEIGHTS, load_shipped_detector

    with pytest.raises(FileNotFoundError, match="assistron detector train"):
        load_shipped_detector(tmp_path / "none.pt")
    if SHIPPED_WEIGHTS.is_file():
        det = load_shipped_detector()
        p = det.predict(np.zeros((224, 224, 3), np.uint8), gripper_open=True)
        assert 0.0 <= p <= 1.0 and det.config.variant == "dual"


# --------------------------------------------------------------- untrusted files (never run code)


@pytest.mark.filterwarnings("ignore:Detected pickle protocol:UserWarning")
@pytest.mark.parametrize("container", ["torch-zip", "torch-legacy", "pickle"])
def test_malicious_weights_never_run_code(tmp_path: Path, container: str) -> None:
    marker = tmp_path / "pwned"
    path = tmp_path / "evil.pt"
    blob = {"format": "assistron.detector", "config": {}, "nets": {"close": UnsafePickle(marker)}}
    if container == "torch-zip":
        torch.save(blob, path)
    elif container == "torch-legacy":
        torch.save(blob, path, _use_new_zipfile_serialization=False)
    else:
        path.write_bytes(pickle.dumps(blob))
    for load in (InteractionDetector.load, lambda p: load_imagenet_weights(InteractionNet(32), p)):
        with pytest.raises(ConfigError, match=r"pickled Python objects \(posix.system") as exc:
            load(path)
        assert "never runs code" in str(exc.value) and str(path) in str(exc.value)
    assert not marker.exists()
    with contextlib.suppress(Exception):  # the payload is live: an unsafe loader runs it
        if container == "pickle":
            pickle.loads(path.read_bytes())
        else:
            torch.load(path, weights_only=False)
    assert marker.exists()


def test_corrupt_or_inconsistent_detector_files(tmp_path: Path) -> None:
    """Found by tests/fuzz/test_fuzz_checkpoint.py: each was a raw torch/KeyError/TypeError or
    a detector with NaN weights / std 0 (NaN p_it)."""
    det = InteractionDetector(DetectorConfig(image_size=32, variant="unified"))
    path = det.save(tmp_path / "d.pt")
    raw = path.read_bytes()
    (tmp_path / "cut.pt").write_bytes(raw[: len(raw) // 3])
    with pytest.raises(ConfigError, match="not a readable weights file"):
        InteractionDetector.load(tmp_path / "cut.pt")
    with zipfile.ZipFile(path) as z:  # flip one bit of the largest tensor
        info = max(z.infolist(), key=lambda i: i.file_size)
    head = info.header_offset
    start = head + 30 + int.from_bytes(raw[head + 26 : head + 28], "little")
    start += int.from_bytes(raw[head + 28 : head + 30], "little")
    flipped = bytearray(raw)
    flipped[start + 100] ^= 0x04
    (tmp_path / "flip.pt").write_bytes(bytes(flipped))
    with pytest.raises(ConfigError, match="CRC32 mismatch"):
        InteractionDetector.load(tmp_path / "flip.pt")
    blob = torch.load(path, weights_only=True)
    edits = {
        "std": (lambda b: b["config"].__setitem__("std", [0.2, 0.0, 0.2]), "std must be 3"),
        "size": (lambda b: b["config"].__setitem__("image_size", 10**6), "image_size must be"),
        "key": (lambda b: b["config"].__setitem__("dropout", 0.1), "unknown detector config"),
        "noconf": (lambda b: b.pop("config"), "lacks 'config'"),
        "nets": (lambda b: b.__setitem__("nets", [1, 2]), "'nets' must be a dict"),
        "nan": (lambda b: b["nets"]["unified"]["fc.bias"].fill_(float("nan")), "NaN or Inf"),
        "bias": (lambda b: b["nets"]["unified"].pop("fc.bias"), r"fc.bias of shape None"),
        "int": (
            lambda b: b["nets"]["unified"].__setitem__("fc.bias", torch.zeros(2, dtype=int)),
            "must be a float tensor",
        ),
    }
    for name, (edit, match) in edits.items():
        b = torch.load(path, weights_only=True)
        edit(b)
        torch.save(b, tmp_path / f"{name}.pt")
        with pytest.raises(ConfigError, match=match):
            InteractionDetector.load(tmp_path / f"{name}.pt")
    assert InteractionDetector.load(path).config.variant == blob["config"]["variant"]
    with pytest.raises(MissingFileError):
        InteractionDetector.load(tmp_path / "none.pt")
