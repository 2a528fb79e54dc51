import os
import pickle

import pytest
import torch

from dfnet.checkpoint import atomic_write_bytes, load_checkpoint, save_checkpoint
from dfnet.errors import CheckpointError


class _Exploit:
    """Unpickling this runs ``os.system``: a crafted checkpoint must never get that far."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_crafted_checkpoint_is_refused_without_running_code(tmp_path):
    marker = tmp_path / "pwned"
    bad = tmp_path / "evil.pt"
    torch.save({"model": {"w": torch.zeros(1)}, "payload": _Exploit(marker)}, bad)
    with pytest.raises(CheckpointError, match="refused to load"):
        load_checkpoint(bad)
    assert not marker.exists()
    # the same with a raw pickle file instead of torch's zip container
    raw = tmp_path / "evil.pkl"
    raw.write_bytes(pickle.dumps(_Exploit(marker)))
    with pytest.raises(CheckpointError):
        load_checkpoint(raw)
    assert not marker.exists()


def test_checkpoint_round_trip_is_self_describing(tmp_path):
    path = tmp_path / "run" / "checkpoint.pt"
    save_checkpoint(path, {"model": {"w": torch.arange(3.0)}, "step": 7, "config": {"lr": 1e-4}})
    ck = load_checkpoint(path)
    assert ck["step"] == 7 and ck["config"] == {"lr": 1e-4} and torch.equal(ck["model"]["w"], torch.arange(3.0))
    assert ck["format_version"] == 1 and isinstance(ck["torch_version"], str)
    assert [p.name for p in path.parent.iterdir()] == ["checkpoint.pt"]  # no temp files left behind


def test_truncated_checkpoint_gives_clear_error(tmp_path):
    path = tmp_path / "c.pt"
    save_checkpoint(path, {"w": torch.randn(100)})
    path.write_bytes(path.read_bytes()[:50])
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        load_checkpoint(path)
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "missing.pt")


def test_atomic_write_keeps_old_content_when_writing_fails(tmp_path):
    path = tmp_path / "f.bin"
    atomic_write_bytes(path, b"old")

    with pytest.raises(TypeError):
        atomic_write_bytes(path, object())  # the write itself fails midway
    assert path.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.bin"]
