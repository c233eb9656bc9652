"""The offline all-MiniLM-L6-v2 instruction encoder."""

from __future__ import annotations

import pytest
import torch

TASKS = [
    "open the drawer",
    "put the grape in the drawer",
    "put the avocado in the box",
    "put the marker pen in the red cup",
    "put the toothpaste in the blue cup",
]


def test_matches_reference_sentence_transformers(text_encoder):
    # First values of sentence-transformers' all-MiniLM-L6-v2 embedding of "open the drawer",
    # computed once with transformers 5.23.0 (mean pooling + L2 norm), max abs diff 1.5e-7.
    e = text_encoder("open the drawer")
    assert e.shape == (384,)
    torch.testing.assert_close(e.norm(), torch.tensor(1.0))
    ref = torch.tensor([-0.02372, 0.03620, -0.04186, 0.01226, -0.04823])
    torch.testing.assert_close(e[:5], ref, atol=2e-4, rtol=0)


@pytest.mark.parametrize(
    ("paraphrase", "task"),
    [
        ("could you open the drawer", 0),
        ("please pull the drawer open", 0),
        ("drop the grape into the drawer", 1),
        ("place the avocado inside the box", 2),
        ("put the pen in the red mug", 3),
        ("stick the toothpaste tube in the blue cup", 4),
    ],
)
def test_paraphrase_is_closest_to_its_task(text_encoder, paraphrase, task):
    sims = text_encoder.encode(TASKS) @ text_encoder(paraphrase)
    assert int(sims.argmax()) == task, sims


def test_cache_and_whitespace(text_encoder):
    a = text_encoder("  open   the drawer ")
    b = text_encoder("open the drawer")
    assert torch.equal(a, b)
    with pytest.raises(ValueError, match="empty prompt"):
        text_encoder("")
