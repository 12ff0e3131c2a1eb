import pytest
import torch

from pairgs_ros.device import resolve_device
from pairgs_ros.errors import PairGSError


def test_auto_is_cuda_when_there_is_one():
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    assert resolve_device("cpu") == torch.device("cpu") == resolve_device(torch.device("cpu"))


def test_unknown_and_unavailable_devices_are_one_line_errors(monkeypatch):
    with pytest.raises(PairGSError, match="unknown device 'gpu'"):
        resolve_device("gpu")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(PairGSError, match="torch sees no CUDA device"):
        resolve_device("cuda")
    assert resolve_device("auto") == torch.device("cpu")
