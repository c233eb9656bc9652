"""assistron.files: the crash-safe write the recorder and the frame cache share."""

import os

from assistron import files


def test_atomic_write_replaces_the_file_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "sub" / "manifest.json"
    files.atomic_write_bytes(target, b"old")
    files.atomic_write_bytes(target, b"new")
    assert target.read_bytes() == b"new"
    assert sorted(p.name for p in target.parent.iterdir()) == ["manifest.json"]
    files.fsync_path(target.parent)  # a folder can be synced by path too


def test_the_temporary_name_is_the_one_crash_clean_up_looks_for(tmp_path):
    name = files.tmp_name(tmp_path / "frames_64.wrist.npy").name
    assert name == f"frames_64.wrist.npy.tmp-{os.getpid()}"
    assert (tmp_path / name).match("frames_64.*.tmp-*")
