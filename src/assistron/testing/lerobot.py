"""Random LeRobot policies for tests and benchmarks only: no weights, no downloads.

* :func:`tiny_pi05` -- lerobot's real ``PI05Policy`` with two-layer Gemma towers (widths 64 /
  32) and a one-layer SigLIP on 32 x 32 images, chunks 50 x 32 like pi0.5.
* :func:`tiny_smolvla` -- lerobot's real ``SmolVLAPolicy`` on a two-layer SmolVLM config.
* :func:`write_openpi_checkpoint` -- a tiny random pi0.5 written as openpi's JAX -> PyTorch
  converter writes pi05_droid (openpi's key layout, ``norm_stats.json``), for the import
  tests; :func:`tiny_pi05_architecture` builds tiny pi0.5s while a checkpoint loads.
* :func:`random_pi05` -- a full-size pi0.5 (PaliGemma 2B + 300M expert) with random weights,
  for latency benchmarks on a GPU.

Shrinking: pi0.5 hard-codes its Gemma variants (``get_gemma_config``) and PaliGemma's
vision/projection sizes, so :func:`tiny_pi05` swaps the two factories of
``lerobot.policies.pi05.modeling_pi05`` during construction only and resizes the
vision->text projector afterwards. SmolVLA reads its backbone config and processor from
``vlm_model_name``: a local folder holding a tiny ``SmolVLMConfig`` and tokenizer does. Its
processor is only used for the tokenizer's image token ids, and the SmolVLM processor needs
``num2words`` (lerobot's ``smolvla`` extra, not installed here), so during construction
``AutoProcessor`` is given the tokenizer alone (:func:`offline_smolvlm_processor`).
Freshly initialised zero parameters (pi0.5's AdaRMS conditioning among them, which would make
every step ignore its time) are re-drawn, as lerobot's own tests do. Tokenizers are tiny
word-level ones built here and saved to a local folder, so lerobot's own processor factories
load them offline.
"""

from __future__ import annotations

import tempfile
import types
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any
from unittest import mock

import numpy as np
import torch

from assistron.policies.lerobot.policy import LeRobotFlowPolicy, ObservationMap

PROMPT_WORDS = ("open", "close", "the", "drawer", "cabinet", "pick", "up", "cup", "place", "it")
"""Words the tiny tokenizers know (others map to the unknown token)."""


def _word_tokenizer(words: list[str], pad: str, unk: str, **special: str) -> Any:
    """A word-level ``PreTrainedTokenizerFast`` (whitespace/punctuation split)."""
    from tokenizers import Tokenizer, models, pre_tokenizers
    from transformers import PreTrainedTokenizerFast

    vocab = {w: i for i, w in enumerate(dict.fromkeys([pad, unk, *special.values(), *words]))}
    tok = Tokenizer(models.WordLevel(vocab, unk_token=unk))
    tok.pre_tokenizer = pre_tokenizers.Whitespace()
    extra = {"extra_special_tokens": special} if special else {}
    return PreTrainedTokenizerFast(tokenizer_object=tok, pad_token=pad, unk_token=unk, **extra)


@contextmanager
def _folder(workdir: str | Path | None, name: str) -> Iterator[Path]:
    """``workdir/name`` (kept), or a temporary folder removed afterwards."""
    if workdir is not None:
        path = Path(workdir) / name
        path.mkdir(parents=True, exist_ok=True)
        yield path
        return
    with tempfile.TemporaryDirectory(prefix=f"assistron-{name}-") as tmp:
        yield Path(tmp)


def _redraw_zeros(module: torch.nn.Module, std: float = 0.02) -> None:
    with torch.no_grad():
        for p in module.parameters():
            if not p.any():
                p.normal_(std=std)


def droid_stats(kind: str, state_dim: int = 8, action_dim: int = 8) -> dict[str, dict]:
    """Non-trivial DROID-like statistics: joint velocities of asymmetric range, gripper 0..1.

    ``kind``: "quantiles" (pi0.5: q01/q99) or "mean_std" (SmolVLA).
    """
    lo = -torch.linspace(0.5, 2.0, action_dim)
    hi = torch.linspace(0.3, 1.5, action_dim)
    lo[-1], hi[-1] = 0.0, 1.0  # the gripper
    s_lo, s_hi = torch.full((state_dim,), -2.5), torch.full((state_dim,), 2.5)
    s_lo[-1], s_hi[-1] = 0.0, 1.0
    if kind == "quantiles":
        return {
            "observation.state": {"q01": s_lo, "q99": s_hi},
            "action": {"q01": lo, "q99": hi},
        }
    if kind == "mean_std":
        return {
            "observation.state": {"mean": (s_lo + s_hi) / 2, "std": (s_hi - s_lo) / 4},
            "action": {"mean": (lo + hi) / 2, "std": (hi - lo) / 4},
        }
    raise ValueError(f"kind must be 'quantiles' or 'mean_std'; got {kind!r}")


def _features(image_size: int, state_dim: int, action_dim: int) -> tuple[dict, dict]:
    from lerobot.configs import FeatureType, PolicyFeature

    cams = ObservationMap().cameras.values()
    inputs = {k: PolicyFeature(FeatureType.VISUAL, (3, image_size, image_size)) for k in cams}
    inputs["observation.state"] = PolicyFeature(FeatureType.STATE, (state_dim,))
    return inputs, {"action": PolicyFeature(FeatureType.ACTION, (action_dim,))}


# ----------------------------------------------------------------------------- pi0.5
def _pi05_tokenizer() -> Any:
    words = ["Task", "State", "Action", ":", ",", ";", *PROMPT_WORDS, *map(str, range(256))]
    return _word_tokenizer(words, pad="<pad>", unk="<unk>")


@contextmanager
def _tiny_pi05_factories(image_size: int, patch: int = 8) -> Iterator[None]:
    """pi0.5 built with two-layer Gemma towers and a one-layer SigLIP (construction only)."""
    from lerobot.policies.pi05 import modeling_pi05
    from transformers import PaliGemmaConfig

    def gemma(variant: str) -> Any:
        width = 64 if variant == "gemma_2b" else 32  # the VLM / the action expert
        return modeling_pi05.GemmaConfig(
            width, depth=2, mlp_dim=2 * width, num_heads=2, num_kv_heads=1, head_dim=16
        )

    def paligemma() -> Any:
        vision = {
            "model_type": "siglip_vision_model",
            "hidden_size": 32,
            "patch_size": patch,
            "num_hidden_layers": 1,
            "num_attention_heads": 2,
        }
        return PaliGemmaConfig(vision_config={**vision, "image_size": image_size})

    mapping = {"paligemma": paligemma, "gemma": modeling_pi05.CONFIG_MAPPING["gemma"]}
    with (
        mock.patch.object(modeling_pi05, "get_gemma_config", gemma),
        mock.patch.object(modeling_pi05, "CONFIG_MAPPING", mapping),
    ):
        yield


def _fit_projector(policy: Any) -> None:
    """pi0.5 fixes the vision->text projection at 2048 (PaliGemma 2B); fit the tiny width."""
    _fit_vlm_projector(policy.model.paligemma_with_expert.paligemma.model)


def _fit_vlm_projector(vlm: Any) -> None:
    vision = vlm.config.vision_config
    width = vlm.config.text_config.hidden_size
    vlm.multi_modal_projector.linear = torch.nn.Linear(vision.hidden_size, width)
    vision.projection_dim = width


@contextmanager
def tiny_pi05_architecture(patch: int = 32) -> Iterator[None]:
    """Within the block every ``PI05Policy`` built (by lerobot's own loaders too) is the tiny
    one of :func:`tiny_pi05`, at its config's image resolution, projector fitted: so a tiny
    checkpoint written to disk loads through ``--policy lerobot:DIR`` (tests only)."""
    from lerobot.policies.pi05 import modeling_pi05

    build = modeling_pi05.PaliGemmaWithExpertModel.__init__

    def fitted(self: Any, *args: Any, **kwargs: Any) -> None:
        build(self, *args, **kwargs)
        _fit_vlm_projector(self.paligemma.model)

    with (
        _tiny_pi05_factories(224, patch),
        mock.patch.object(modeling_pi05.PaliGemmaWithExpertModel, "__init__", fitted),
    ):
        yield


def save_pi05_tokenizer(folder: str | Path) -> Path:
    """The tiny word-level tokenizer of :func:`tiny_pi05`, saved to ``folder`` (offline)."""
    _pi05_tokenizer().save_pretrained(folder)
    return Path(folder)


def openpi_norm_stats(seed: int = 0, dims: int = 8) -> dict[str, dict[str, list[float]]]:
    """Random statistics in openpi's ``norm_stats.json`` format (``{"norm_stats": {"state":
    {mean, std, q01, q99}, "actions": {...}}}``): DROID-like joint ranges, gripper 0..1."""
    rng = np.random.default_rng(seed)
    out = {}
    for key, lo, hi in (("state", (-2.8, -0.5), (0.5, 2.8)), ("actions", (-0.9, -0.2), (0.2, 0.9))):
        q01, q99 = rng.uniform(*lo, dims), rng.uniform(*hi, dims)
        q01[dims - 1], q99[dims - 1] = 0.0, rng.uniform(0.8, 1.0)  # the gripper
        mean, std = (q01 + q99) / 2, (q99 - q01) / 4
        out[key] = {
            "mean": mean.tolist(),
            "std": std.tolist(),
            "q01": q01.tolist(),
            "q99": q99.tolist(),
        }
    return {"norm_stats": out}


def write_openpi_checkpoint(
    folder: str | Path, seed: int = 0, horizon: int = 15, stats_seed: int = 0
) -> Path:
    """What openpi's JAX -> PyTorch converter writes for pi05_droid, for a tiny random pi0.5:
    ``model.safetensors`` in openpi's ``PI0Pytorch`` key layout (``safetensors.torch.
    save_model`` of the model, as the converter does), its ``config.json`` and
    ``assets/droid/norm_stats.json`` in openpi's format (tests only; see
    :func:`tiny_pi05_architecture` to load it)."""
    import json

    from lerobot.configs import FeatureType, PolicyFeature
    from lerobot.policies.pi05 import PI05Config, PI05Policy
    from safetensors.torch import save_model

    folder = Path(folder)
    (folder / "assets" / "droid").mkdir(parents=True, exist_ok=True)
    view = PolicyFeature(FeatureType.VISUAL, (3, 224, 224))
    cfg = PI05Config(
        device="cpu",
        chunk_size=horizon,
        n_action_steps=horizon,
        text_tokenizer_name="unused",
        input_features={
            "observation.images.base_0_rgb": view,
            "observation.state": PolicyFeature(FeatureType.STATE, (8,)),
        },
        output_features={"action": PolicyFeature(FeatureType.ACTION, (8,))},
    )
    with torch.random.fork_rng(devices=[]), tiny_pi05_architecture():
        torch.manual_seed(seed)
        policy = PI05Policy(cfg)
        _redraw_zeros(policy)
    # openpi's PaliGemma ties its input embedding to lm_head, and save_model keeps one name of
    # a shared tensor (lm_head, the first in order): LeRobot's key conversion restores the other
    vlm = policy.model.paligemma_with_expert.paligemma
    vlm.model.language_model.embed_tokens.weight = vlm.lm_head.weight
    save_model(policy.model, str(folder / "model.safetensors"))
    converter = {
        "action_dim": 32,
        "action_horizon": horizon,
        "paligemma_variant": "gemma_2b",
        "action_expert_variant": "gemma_300m",
        "precision": "float32",
    }
    (folder / "config.json").write_text(json.dumps(converter, indent=2))
    stats = json.dumps(openpi_norm_stats(stats_seed), indent=2)
    (folder / "assets" / "droid" / "norm_stats.json").write_text(stats)
    return folder


def tiny_pi05(
    seed: int = 0,
    workdir: str | Path | None = None,
    image_size: int = 32,
    features: ObservationMap | None = None,
    device: str = "cpu",
) -> LeRobotFlowPolicy:
    """A random, tiny lerobot pi0.5 (chunks 50 x 32, 8 action dims) -- tests/benchmarks only.

    ``workdir``: keep its tokenizer there (else a temporary folder, removed once loaded).
    """
    from lerobot.policies.pi05 import PI05Config, PI05Policy
    from lerobot.policies.pi05.processor_pi05 import make_pi05_pre_post_processors

    inputs, outputs = _features(image_size, 8, 8)
    with _folder(workdir, "pi05-tokenizer") as tok_dir, torch.random.fork_rng(devices=[]):
        _pi05_tokenizer().save_pretrained(tok_dir)
        cfg = PI05Config(
            device=device,
            image_resolution=(image_size, image_size),
            tokenizer_max_length=48,
            text_tokenizer_name=str(tok_dir),
            input_features=inputs,
            output_features=outputs,
        )
        torch.manual_seed(seed)
        with _tiny_pi05_factories(image_size):
            policy = PI05Policy(cfg)
        _fit_projector(policy)
        _redraw_zeros(policy)
        policy.to(device)
        pre, post = make_pi05_pre_post_processors(cfg, droid_stats("quantiles"))
    return LeRobotFlowPolicy(policy, pre, post, features=features)


def random_pi05(
    seed: int = 0, device: str = "cuda", dtype: torch.dtype = torch.bfloat16
) -> LeRobotFlowPolicy:
    """A full-size pi0.5 (PaliGemma 2B + Gemma 300M expert, 224 x 224 views, 200 prompt tokens)
    with random weights: for latency benchmarks only (about 7 GB of weights in bfloat16)."""
    from lerobot.policies.pi05 import PI05Config, PI05Policy
    from lerobot.policies.pi05.processor_pi05 import make_pi05_pre_post_processors

    inputs, outputs = _features(224, 8, 8)
    with _folder(None, "pi05-tokenizer") as tok_dir, torch.random.fork_rng(devices=[]):
        _pi05_tokenizer().save_pretrained(tok_dir)
        cfg = PI05Config(
            device=device,
            dtype=dtype,
            text_tokenizer_name=str(tok_dir),
            input_features=inputs,
            output_features=outputs,
        )
        torch.manual_seed(seed)
        with torch.device(device):
            policy = PI05Policy(cfg)
        _redraw_zeros(policy)
        pre, post = make_pi05_pre_post_processors(cfg, droid_stats("quantiles"))
    return LeRobotFlowPolicy(policy, pre, post)


# ----------------------------------------------------------------------------- SmolVLA
SMOLVLM_SPECIAL = {
    "fake_image_token": "<fake_token_around_image>",
    "global_image_token": "<global-img>",
    "image_token": "<image>",
}


def _save_tiny_smolvlm(folder: Path, image_size: int) -> None:
    """A tiny SmolVLM backbone config and its tokenizer, loadable from ``folder`` offline."""
    from transformers import SmolVLMConfig

    tok = _word_tokenizer(list(PROMPT_WORDS), "<pad>", "<unk>", **SMOLVLM_SPECIAL)
    text = {
        "model_type": "llama",
        "hidden_size": 64,
        "intermediate_size": 128,
        "num_hidden_layers": 2,
        "num_attention_heads": 4,
        "num_key_value_heads": 2,
        "head_dim": 16,
        "vocab_size": 64,
    }
    vision = {
        "hidden_size": 32,
        "intermediate_size": 64,
        "num_hidden_layers": 1,
        "num_attention_heads": 2,
        "image_size": image_size,
        "patch_size": 8,
    }
    SmolVLMConfig(text_config=text, vision_config=vision, scale_factor=2).save_pretrained(folder)
    tok.save_pretrained(folder)


@contextmanager
def offline_smolvlm_processor() -> Iterator[None]:
    """SmolVLA takes only ``processor.tokenizer``'s image token ids from its backbone's
    processor; give ``AutoProcessor`` the tokenizer alone (no ``num2words`` needed)."""
    from lerobot.policies.smolvla import smolvlm_with_expert
    from transformers import AutoTokenizer

    class TokenizerOnly:
        @staticmethod
        def from_pretrained(name: str, **kwargs: Any) -> Any:
            kwargs.pop("code_revision", None)
            return types.SimpleNamespace(tokenizer=AutoTokenizer.from_pretrained(name, **kwargs))

    with mock.patch.object(smolvlm_with_expert, "AutoProcessor", TokenizerOnly):
        yield


def tiny_smolvla(
    seed: int = 0,
    workdir: str | Path | None = None,
    image_size: int = 64,
    features: ObservationMap | None = None,
    device: str = "cpu",
) -> LeRobotFlowPolicy:
    """A random, tiny lerobot SmolVLA (chunks 50 x 32, 8 action dims) -- tests/benchmarks
    only. ``workdir``: keep its backbone config and tokenizer there (needed to reload it)."""
    from lerobot.policies.smolvla import SmolVLAConfig, SmolVLAPolicy
    from lerobot.policies.smolvla.processor_smolvla import make_smolvla_pre_post_processors

    inputs, outputs = _features(image_size, 8, 8)
    with _folder(workdir, "smolvlm") as vlm_dir, torch.random.fork_rng(devices=[]):
        _save_tiny_smolvlm(vlm_dir, image_size)
        cfg = SmolVLAConfig(
            device=device,
            vlm_model_name=str(vlm_dir),
            load_vlm_weights=False,
            resize_imgs_with_padding=(image_size, image_size),
            input_features=inputs,
            output_features=outputs,
        )
        torch.manual_seed(seed)
        with offline_smolvlm_processor():
            policy = SmolVLAPolicy(cfg)
        _redraw_zeros(policy)
        policy.to(device)
        pre, post = make_smolvla_pre_post_processors(cfg, droid_stats("mean_std"))
    return LeRobotFlowPolicy(policy, pre, post, features=features)
