"""assistron.util.files: the crash-safe write the recorder and the frame cache share."""

import os

from assistron.util import files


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


def test_npz_files_round_trip_and_refuse_other_formats_newer_versions_and_garbage(tmp_path):
    import numpy as np
    import pytest

    from assistron.errors import DataError
    from assistron.util.files import read_npz, write_npz

    path = tmp_path / "x.npz"
    write_npz(path, "assistron.thing", 2, {"a": np.arange(3)}, compressed=True)
    data = read_npz(path, "assistron.thing", 2, "thing")
    assert data["a"].tolist() == [0, 1, 2] and str(data["format"]) == "assistron.thing"
    assert not list(tmp_path.glob("*.tmp-*"))  # written through a temporary, moved in place
    with pytest.raises(DataError, match="is not a other file"):
        read_npz(path, "assistron.other", 2, "other")
    with pytest.raises(DataError, match="has version 2; upgrade assistron"):
        read_npz(path, "assistron.thing", 1, "thing")
    path.write_bytes(b"not a zip")
    with pytest.raises(DataError, match=r"not a readable thing file .*; re-record it"):
        read_npz(path, "assistron.thing", 2, "thing", "; re-record it")
