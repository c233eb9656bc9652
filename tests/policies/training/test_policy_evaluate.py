"""Closed-loop evaluation: failure-phase classification and a short rollout in the sim."""

from __future__ import annotations

import json

import pytest
import torch

from assistron.policies.embedded import EmbeddedPolicy, EmbeddedProcessor, tiny_config
from assistron.policies.training.evaluate import (
    EvalConfig,
    SubtaskOutcome,
    classify_failure,
    evaluate_policy,
    summarize,
    write_report,
)


def test_classify_failure():
    assert classify_failure(True, 0.5, 0.03) is None
    assert classify_failure(False, 0.031, 0.03) == "approach"
    assert classify_failure(False, 0.029, 0.03) == "contact"
    assert classify_failure(False, 0.05, 0.03, touched=True) == "contact"


def test_summarize_counts_phases():
    mk = lambda s, d, f, g=False: SubtaskOutcome("open_drawer", 0, s, 10, d, d <= 0.03, g, f)  # noqa: E731
    out = summarize(
        [
            mk(True, 0.01, None, True),
            mk(False, 0.2, "approach"),
            mk(False, 0.02, "contact", True),
            mk(False, float("nan"), "setup"),
        ]
    )
    assert out["attempts"] == 3 and out["setup_failures"] == 1
    assert out["success_rate"] == pytest.approx(1 / 3)
    assert out["approach_failures"] == 1 and out["contact_failures"] == 1
    assert out["reach_rate"] == pytest.approx(2 / 3) and out["grasp_rate"] == pytest.approx(2 / 3)


def test_short_closed_loop_rollout(text_encoder, tmp_path):
    torch.manual_seed(0)
    cfg = tiny_config()
    policy = EmbeddedPolicy(
        cfg, EmbeddedProcessor(cfg, image_hw=(224, 224)), text_encoder=text_encoder
    ).eval_mode()
    ecfg = EvalConfig(
        seeds=(0,), subtasks=("open_drawer", "grape_in_drawer"), max_subtask_seconds=0.5
    )
    report = evaluate_policy(policy, ecfg, progress=False)
    assert set(report.per_subtask) == {"open_drawer", "grape_in_drawer"}
    drawer = report.per_subtask["open_drawer"]
    assert drawer["attempts"] == 1 and drawer["success_rate"] == 0.0  # untrained, 8 steps
    assert drawer["approach_failures"] + drawer["contact_failures"] == 1
    assert report.sequence["seeds"] == 1 and report.sequence["mean_partial_success"] == 0.0
    sub = [e for e in report.episodes if e["protocol"] == "subtask"]
    assert all(e["steps"] == 8 or e["failure"] == "setup" for e in sub)
    path = write_report(report, tmp_path / "policy.json")
    assert json.loads(path.read_text())["meta"]["seeds"] == [0]
