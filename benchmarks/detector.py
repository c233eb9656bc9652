"""Interaction-detector benchmark: CPU latency per frame and the paper's ablation table.

    python benchmarks/detector.py --latency-only                 # latency at the shipped size
    python benchmarks/detector.py --episodes data/expert         # + train/eval the 3 variants
    python benchmarks/detector.py --synthetic 40                 # smoke test on synthetic data

The table (paper Tab. "interaction_metrics": dual / dual w/o augmentation / unified; accuracy
and AP, overall and per detector) is computed on held-out *episodes*. Results are merged into
``benchmarks/results/detector.json``. Synthetic results are a smoke test of the pipeline, not a
reproduction of the paper's numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from assistron.detector.cli import episode_groups  # noqa: E402
from assistron.detector.data import (  # noqa: E402
    WristFrameDataset,
    label_counts,
    load_recorded_episodes,
)
from assistron.detector.evaluate import evaluate_detector, format_table, plot_episode  # noqa: E402
from assistron.detector.labels import split_episodes  # noqa: E402
from assistron.detector.model import DetectorConfig, InteractionDetector  # noqa: E402
from assistron.detector.train import TrainConfig, train_detector  # noqa: E402
from assistron.testing.detector import make_synthetic_episodes  # noqa: E402
from assistron.util.files import atomic_write_text  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "detector.json"
VARIANTS: dict[str, tuple[str, bool]] = {  # name -> (variant, augment)
    "dual": ("dual", True),
    "dual_no_aug": ("dual", False),
    "unified": ("unified", True),
}


@torch.no_grad()
def measure_latency(
    image_size: int, threads: int, camera: int = 224, iters: int = 100, warmup: int = 10
) -> dict[str, Any]:
    """Per-frame latency of ``InteractionDetector.predict`` on one uint8 camera frame
    (resize + normalization + ResNet-18 + softmax), median / p90 over ``iters`` calls."""
    torch.set_num_threads(threads)
    det = InteractionDetector(DetectorConfig(image_size=image_size))
    img = np.random.default_rng(0).integers(0, 256, (camera, camera, 3), dtype=np.uint8)
    for i in range(warmup):
        det.predict(img, gripper_open=bool(i % 2))
    times = []
    for i in range(iters):
        t0 = time.perf_counter()
        det.predict(img, gripper_open=bool(i % 2))
        times.append(1000 * (time.perf_counter() - t0))
    times.sort()
    return {
        "image_size": image_size,
        "camera": camera,
        "threads": threads,
        "iters": iters,
        "median_ms": statistics.median(times),
        "p90_ms": times[int(0.9 * (len(times) - 1))],
        "min_ms": times[0],
    }


def run_table(
    episodes: list[dict[str, Any]],
    source: str,
    cfg: TrainConfig,
    test_fraction: float,
    plot: Path | None,
    log: Path | None,
    groups: list | None = None,
    save_dual: Path | None = None,
    gripper_key: str | None = None,
) -> dict[str, Any]:
    """Train the three variants on the training episodes and evaluate on the held-out ones."""
    train_ids, test_ids = split_episodes(len(episodes), test_fraction, cfg.seed, groups)
    train = [episodes[i] for i in train_ids]
    test = [episodes[i] for i in test_ids]
    all_counts = label_counts(episodes)
    test_ds = WristFrameDataset(test, cfg.image_size, episode_ids=test_ids)
    out: dict[str, Any] = {
        "source": source,
        "synthetic": source.startswith("synthetic"),
        "split": {"seed": cfg.seed, "train_ids": train_ids, "test_ids": test_ids},
        "counts": {"all": all_counts, "test": test_ds.counts()},
        "train_config": {k: v for k, v in vars(cfg).items() if k != "augment"},
        "variants": {},
    }
    for name, (variant, augment) in VARIANTS.items():
        vcfg = TrainConfig(**{**vars(cfg), "augment": augment})
        print(
            f"== {name}: {variant} detector, augmentation {'on' if augment else 'off'}", flush=True
        )
        det, rep = train_detector(train, vcfg, variant, log_path=log)  # type: ignore[arg-type]
        res = evaluate_detector(det, test, dataset=test_ds)
        res.pop("counts")
        res["train_seconds"] = rep["train_seconds"]
        res["train_counts"] = rep["data"]
        print(
            f"   {name}: acc {res['overall']['accuracy']:.3f} AP {res['overall']['ap']:.3f}",
            flush=True,
        )
        res["final_epoch"] = [
            h
            for h in rep["history"]
            if h["epoch"] == max(x["epoch"] for x in rep["history"] if x["net"] == h["net"])
        ]
        out["variants"][name] = res
        if name == "dual" and save_dual is not None:
            det.config.meta["split"] = {"source": source, **out["split"]}
            det.config.meta["gripper_key"] = gripper_key
            det.save(save_dual)
            out["saved_dual"] = str(save_dual)
        if name == "dual" and plot is not None:
            plot_episode(det, test[0], plot, title=f"p_it along held-out episode {test_ids[0]}")
            out["plot"] = str(plot)
    print(format_table(out["variants"]), flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    src = ap.add_mutually_exclusive_group()
    src.add_argument("--episodes", type=Path, help="recording root (assistron.recording)")
    src.add_argument("--synthetic", type=int, metavar="N", help="N synthetic episodes")
    ap.add_argument("--latency-only", action="store_true")
    ap.add_argument("--skip-latency", action="store_true", help="keep the stored latency")
    ap.add_argument("--save-dual", type=Path, default=None, help="save the dual detector here")
    ap.add_argument("--image-size", type=int, default=96)
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--max-steps", type=int, default=None)
    ap.add_argument("--max-episodes", type=int, default=None, help="use the first N episodes")
    ap.add_argument("--gripper-key", default=None, help="e.g. action (commanded gripper)")
    ap.add_argument("--group-by", default=None, help="split by this extra (e.g. seed)")
    ap.add_argument("--frame-stride", type=int, default=1, help="train on every n-th frame")
    ap.add_argument("--test-fraction", type=float, default=0.2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--weights", type=Path, default=None, help="local ImageNet resnet18 .pth")
    ap.add_argument("--plot", type=Path, default=None, help="PNG of p_it along a test episode")
    ap.add_argument("--log", type=Path, default=None, help="JSON-lines training log")
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    results: dict[str, Any] = json.loads(args.out.read_text()) if args.out.exists() else {}
    results["environment"] = {
        "torch": torch.__version__,
        "cpu_threads": args.threads,
        "cpu_count": os.cpu_count(),
        "machine": platform.machine(),
        "load_average_1min": os.getloadavg()[0],
        "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    lat = []
    for threads in () if args.skip_latency else (2, 1):
        lat.append(measure_latency(args.image_size, threads))
        if args.image_size != 224:
            lat.append(measure_latency(224, threads, iters=50))  # the paper's resolution
    torch.set_num_threads(args.threads)
    results["latency"] = (
        results.get("latency")
        if args.skip_latency
        else {
            "shipped_image_size": args.image_size,
            "target_ms": 20.0,
            "per_frame": lat,
            "note": "uint8 224x224 camera frame -> p_it, one detector call, batch 1, CPU; the "
            "machine is shared, see environment.load_average_1min",
        }
    )
    for r in lat:
        print(
            f"latency @{r['image_size']}: median {r['median_ms']:.1f} ms, "
            f"p90 {r['p90_ms']:.1f} ms ({r['threads']} threads)",
            flush=True,
        )

    if not args.latency_only:
        if args.episodes is None and args.synthetic is None:
            raise SystemExit("give --episodes ROOT or --synthetic N (or --latency-only)")
        if args.synthetic is not None:
            episodes = make_synthetic_episodes(args.synthetic, seed=10_000, size=64)
            source = f"synthetic:{args.synthetic}"
        else:
            idx = None if args.max_episodes is None else list(range(args.max_episodes))
            episodes = load_recorded_episodes(
                args.episodes, idx, args.gripper_key, args.image_size, progress=True
            )
            source = str(Path(args.episodes).resolve())
        cfg = TrainConfig(
            epochs=args.epochs,
            image_size=args.image_size,
            seed=args.seed,
            num_threads=args.threads,
            max_steps=args.max_steps,
            frame_stride=args.frame_stride,
            imagenet_weights=None if args.weights is None else str(args.weights),
        )
        key = "table_synthetic_smoke" if args.synthetic is not None else "table"
        groups = episode_groups(episodes, args.group_by)
        results[key] = run_table(
            episodes,
            source,
            cfg,
            args.test_fraction,
            args.plot,
            args.log,
            groups,
            args.save_dual,
            args.gripper_key,
        )
        results[key]["gripper_key"] = args.gripper_key
        results[key]["group_by"] = args.group_by
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(results, indent=2) + "\n")
    print(f"wrote {args.out}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
