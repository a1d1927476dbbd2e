"""Fixtures of the whole suite: no network, a private cache, the tiny CLIP."""

from __future__ import annotations

import socket

import pytest

from tests.common import make_tiny_encoder, register_tiny_model


@pytest.fixture(autouse=True)
def _no_network_and_private_cache(monkeypatch, tmp_path):
    """Tests never touch the network, and ONNX exports go to a per-test cache."""

    def refuse(*args, **kwargs):
        raise OSError("network access is disabled in tests")

    monkeypatch.setattr(socket, "create_connection", refuse)
    monkeypatch.setattr(socket.socket, "connect", refuse)
    monkeypatch.setenv("TEXT2MESH_CACHE", str(tmp_path / "cache"))


@pytest.fixture(scope="session")
def tiny_model_name() -> str:
    """The name of the tiny open_clip config (registered with open_clip)."""
    return register_tiny_model()


@pytest.fixture(scope="session")
def tiny_encoder():
    """The tiny CLIP, random weights of seed 0."""
    return make_tiny_encoder()
