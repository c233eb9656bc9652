"""The downscaled-frame cache of ``read_episodes``: same batches as decoding, rebuilt when stale."""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest
import torch

from assistron.policies.embedded import tiny_config
from assistron.policies.training.data import (
    ChunkDataset,
    frame_cache_paths,
    read_episodes,
    synthetic_episodes,
)
from assistron.recording import EpisodeWriter, RecordingError
from policies.training.recording_helpers import add_episodes, write_recording

SIZE = 32


@pytest.fixture()
def recording(tmp_path):
    root = tmp_path / "rec"
    write_recording(root, synthetic_episodes(4, 10, image_hw=(48, 48), seed=3))
    return root


def _embed(prompts):
    """A deterministic stand-in text embedding (the batches compare images, not language)."""
    return np.stack([np.full(8, float(len(p)), np.float32) for p in prompts])


def _batches(episodes, n=3):
    data = ChunkDataset(episodes, tiny_config(image_size=SIZE), _embed)
    gen = torch.Generator().manual_seed(0)
    out = []
    for _ in range(n):
        idx = torch.randint(0, len(data), (6,), generator=gen)
        out.append(data.batch(idx, augment_shift=2, generator=gen))
    return data, out


def _assert_same_batches(a, b):
    data_a, batches_a = _batches(a)
    data_b, batches_b = _batches(b)
    assert data_a.processor.image_hw == data_b.processor.image_hw == (48, 48)
    for x, y in zip(batches_a, batches_b, strict=True):
        for c in x["images"]:
            assert torch.equal(x["images"][c], y["images"][c])
        for k in ("state", "text", "actions"):
            assert torch.equal(x[k], y[k])


def _assert_same_episodes(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert x.task == y.task and x.source_hw == y.source_hw
        np.testing.assert_array_equal(x.action, y.action)
        np.testing.assert_array_equal(x.state, y.state)
        for c in ("exterior", "wrist"):
            np.testing.assert_array_equal(x.images[c], y.images[c])


def test_cache_written_once_then_memory_mapped_with_identical_batches(recording):
    manifest, files = frame_cache_paths(recording, SIZE)
    decoded = read_episodes(recording, image_size=SIZE, cache=False)
    assert not manifest.exists()
    built = read_episodes(recording, image_size=SIZE)  # decodes and writes the cache
    assert manifest.exists() and all(p.exists() for p in files.values())
    assert not list(manifest.parent.glob("*.tmp-*"))
    meta = json.loads(manifest.read_text())
    assert meta["num_episodes"] == 4 and meta["num_frames"] == 40
    assert meta["episode_lengths"] == [10] * 4 and meta["source_hw"] == [48, 48]
    arr = np.load(files["exterior"])
    assert arr.dtype == np.uint8 and arr.shape == (40, SIZE, SIZE, 3)
    cached = read_episodes(recording, image_size=SIZE)
    assert isinstance(cached[0].images["wrist"].base, np.memmap) or isinstance(
        cached[0].images["wrist"], np.memmap
    )
    _assert_same_episodes(decoded, built)
    _assert_same_episodes(decoded, cached)
    _assert_same_batches(decoded, cached)
    # restricted reads use the cache too
    one_task = read_episodes(recording, image_size=SIZE, tasks=[decoded[1].task], max_episodes=1)
    np.testing.assert_array_equal(one_task[0].images["exterior"], decoded[1].images["exterior"])


def test_cached_read_does_not_decode_videos(recording):
    read_episodes(recording, image_size=SIZE)
    for mp4 in recording.glob("videos/*/chunk-*/file-*.mp4"):
        mp4.write_bytes(b"not a video")  # the rows' digests still name the original videos
    with pytest.raises(RecordingError):
        read_episodes(recording, image_size=SIZE, cache=False)
    assert len(read_episodes(recording, image_size=SIZE)) == 4


def test_grown_recording_rebuilds_the_cache(recording, caplog):
    read_episodes(recording, image_size=SIZE)
    with EpisodeWriter(recording) as w:  # reopen and append one episode
        add_episodes(w, synthetic_episodes(1, 7, image_hw=(48, 48), seed=9))
    with caplog.at_level(logging.WARNING, logger="assistron.policies.training.data"):
        got = read_episodes(recording, image_size=SIZE)
    assert "stale" in caplog.text
    assert len(got) == 5 and len(got[-1]) == 7
    manifest, _ = frame_cache_paths(recording, SIZE)
    assert json.loads(manifest.read_text())["num_episodes"] == 5
    _assert_same_episodes(read_episodes(recording, image_size=SIZE, cache=False), got)


def _flip_byte(path, offset_from_end=100):
    raw = bytearray(path.read_bytes())
    raw[-offset_from_end] ^= 0xFF
    path.write_bytes(bytes(raw))


@pytest.mark.parametrize("damage", ["flipped_byte", "truncated", "garbled_manifest", "missing"])
def test_corrupt_cache_is_rebuilt_not_trusted(recording, caplog, damage):
    decoded = read_episodes(recording, image_size=SIZE, cache=False)
    read_episodes(recording, image_size=SIZE)
    manifest, files = frame_cache_paths(recording, SIZE)
    if damage == "flipped_byte":
        _flip_byte(files["wrist"])
    elif damage == "truncated":
        files["exterior"].write_bytes(files["exterior"].read_bytes()[:-500])
    elif damage == "garbled_manifest":
        manifest.write_text('{"format": ')
    else:
        files["wrist"].unlink()
    with caplog.at_level(logging.WARNING, logger="assistron.policies.training.data"):
        got = read_episodes(recording, image_size=SIZE)
    assert "corrupt" in caplog.text
    _assert_same_episodes(decoded, got)
    # rebuilt: the next read is clean again
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="assistron.policies.training.data"):
        again = read_episodes(recording, image_size=SIZE)
    assert caplog.text == ""
    _assert_same_episodes(decoded, again)


def test_other_size_has_its_own_cache_and_leftover_temp_files_are_removed(recording):
    manifest, files = frame_cache_paths(recording, SIZE)
    manifest.parent.mkdir(parents=True)
    stale_tmp = files["exterior"].with_name(files["exterior"].name + ".tmp-999999")
    stale_tmp.write_bytes(b"half-written by a killed build")
    read_episodes(recording, image_size=SIZE)
    assert not stale_tmp.exists()
    small = read_episodes(recording, image_size=16)
    assert small[0].images["exterior"].shape == (10, 16, 16, 3)
    assert frame_cache_paths(recording, 16)[0].exists() and manifest.exists()
    # the 32-px cache is still valid after the 16-px one was written
    _assert_same_episodes(
        read_episodes(recording, image_size=SIZE, cache=False),
        read_episodes(recording, image_size=SIZE),
    )
