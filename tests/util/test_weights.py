"""assistron.util.weights: torch files are read without running code from them."""

import pickle

import pytest
import torch

from assistron.errors import ConfigError
from assistron.util.weights import read_torch_file


class _Payload:
    def __reduce__(self):
        return (print, ("code ran",))


def test_tensors_round_trip(tmp_path):
    path = tmp_path / "ok.pt"
    torch.save({"w": torch.arange(4.0), "meta": {"n": 1}}, path)
    blob = read_torch_file(path, "fix it")
    assert torch.equal(blob["w"], torch.arange(4.0)) and blob["meta"] == {"n": 1}


def test_a_file_with_pickled_objects_is_refused_and_names_them(tmp_path, capsys):
    path = tmp_path / "evil.pt"
    torch.save({"w": torch.zeros(1), "x": _Payload()}, path)
    with pytest.raises(ConfigError, match=r"holds pickled Python objects \(.*print\).*fix it"):
        read_torch_file(path, "fix it")
    assert "code ran" not in capsys.readouterr().out
    raw = tmp_path / "evil.pkl"
    raw.write_bytes(pickle.dumps(_Payload()))
    with pytest.raises(ConfigError, match="pickled Python objects"):
        read_torch_file(raw, "fix it")


def test_a_flipped_bit_is_a_corrupt_file_not_a_different_weight(tmp_path):
    path = tmp_path / "w.pt"
    torch.save({"w": torch.ones(256)}, path)
    data = bytearray(path.read_bytes())
    at = data.find(b"\x00\x00\x80?")  # a float 1.0 in the stored tensor
    data[at + 2] ^= 0x01
    path.write_bytes(bytes(data))
    with pytest.raises(ConfigError, match=r"not a readable weights file \(corrupt: CRC32 mismatch"):
        read_torch_file(path, "re-download it", what="weights file")
