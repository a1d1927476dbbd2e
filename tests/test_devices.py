"""The one parser of device settings."""

import pytest
import torch

from text2mesh.devices import resolve_device
from text2mesh.errors import ConfigError


def test_named_and_automatic_devices():
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device(torch.device("cpu")) == torch.device("cpu")
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")


@pytest.mark.parametrize("name, message", [("gpu7", "is not a device"), ("meta", "only cpu, cuda and mps"),
                                           (None, "is not a device")])
def test_what_is_not_a_usable_device_is_one_line(name, message):
    with pytest.raises(ConfigError, match=message) as error:
        resolve_device(name)
    assert "\n" not in str(error.value) and "--device" in str(error.value)


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the message on machines without CUDA")
def test_cuda_without_cuda():
    with pytest.raises(ConfigError, match="CUDA is not available here; use --device cpu"):
        resolve_device("cuda:1")


@pytest.mark.skipif(torch.backends.mps.is_available(), reason="checks the message on machines without an Apple GPU")
def test_mps_without_an_apple_gpu_is_one_line():
    with pytest.raises(ConfigError, match="Apple's MPS is not available here") as error:
        resolve_device("mps")
    assert "\n" not in str(error.value) and "--device cpu" in str(error.value)
