"""symmetrynet.engine.device: device names to torch devices, and the refusals."""

from __future__ import annotations

import pytest
import torch

from symmetrynet.engine.device import DEVICE_NAMES, resolve_device


def test_the_device_names():
    assert DEVICE_NAMES == ("auto", "cpu", "cuda")


def test_cpu_is_the_cpu():
    assert resolve_device("cpu") == torch.device("cpu")


@pytest.mark.parametrize(("cuda", "expected"), [(False, "cpu"), (True, "cuda")])
def test_auto_takes_cuda_when_available(monkeypatch, cuda: bool, expected: str):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: cuda)
    assert resolve_device("auto") == torch.device(expected)


def test_cuda_where_available_is_cuda(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert resolve_device("cuda") == torch.device("cuda")


def test_cuda_without_cuda_is_refused(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(ValueError, match="device 'cuda' requested but CUDA is not available"):
        resolve_device("cuda")


@pytest.mark.parametrize("name", ["tpu", "cuda:0", "CPU", ""])
def test_other_names_are_refused(name: str):
    with pytest.raises(ValueError, match=f"device must be auto, cpu or cuda, got '{name}'"):
        resolve_device(name)
