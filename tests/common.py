"""Shared test helpers: procedural meshes, devices, temporary mesh files."""

from __future__ import annotations

import pytest
import torch

from text2mesh.io import procedural

__all__ = ["procedural", "DEVICES", "cuda_only"]

cuda_only = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")

# Parametrize device-agnostic tests over this; the CUDA case is marked and skipped on CPU machines.
DEVICES = ["cpu", pytest.param("cuda", marks=[pytest.mark.cuda, cuda_only])]
