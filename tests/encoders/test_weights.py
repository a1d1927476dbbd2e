"""Finding pretrained weights locally, downloading only when online, failing fast and clearly offline."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import textwrap
import time

import pytest
import torch

from text2mesh.encoders import load_encoder
from text2mesh.encoders import weights as weights_module
from text2mesh.encoders.weights import find_local_weights, resolve_weights, weight_source
from text2mesh.errors import EncoderError

TAG = "t2mtest"
TINY_URL = "https://weights.example.invalid/clip/models/0123abcd/t2m-tiny.pt"
TINY_HUB = "t2m-org/t2m-tiny-clip/"


@pytest.fixture
def places(tmp_path, monkeypatch):
    """Empty weight locations: $TEXT2MESH_WEIGHTS, a private home (open_clip's ~/.cache/clip), HF cache."""
    from huggingface_hub import constants

    for name in ("TEXT2MESH_OFFLINE", "HF_HUB_OFFLINE", "TRANSFORMERS_OFFLINE"):
        monkeypatch.delenv(name, raising=False)
    home, weights, hub = tmp_path / "home", tmp_path / "weights", tmp_path / "hf" / "hub"
    for directory in (home, weights, hub):
        directory.mkdir(parents=True)
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.setenv("TEXT2MESH_WEIGHTS", str(weights))
    monkeypatch.setattr(constants, "HF_HUB_CACHE", str(hub))
    return {"home": home, "weights": weights, "hub": hub}


@pytest.fixture
def tiny_tag(tiny_model_name, monkeypatch):
    """Give the tiny test model a pretrained tag, as open_clip's registry does for real models."""
    from open_clip import pretrained

    config = {"url": TINY_URL, "hf_hub": TINY_HUB, "mean": (0.5, 0.5, 0.5), "std": (0.25, 0.25, 0.25),
              "quick_gelu": True}
    monkeypatch.setitem(pretrained._PRETRAINED, tiny_model_name, {TAG: config})
    return tiny_model_name


@pytest.fixture(scope="module")
def tiny_quick_gelu_state(tiny_model_name):
    import open_clip

    torch.manual_seed(11)
    model = open_clip.create_model(tiny_model_name, pretrained=None, force_quick_gelu=True).eval()
    return model, model.state_dict()


def _hf_cache_file(hub, repo: str, filename: str):
    folder = hub / f"models--{repo.replace('/', '--')}"
    (folder / "refs").mkdir(parents=True)
    (folder / "refs" / "main").write_text("f00dfeed")
    snapshot = folder / "snapshots" / "f00dfeed"
    snapshot.mkdir(parents=True)
    return snapshot / filename


def _source(model: str, tag: str):
    from open_clip.pretrained import get_pretrained_cfg

    return weight_source(model, tag, get_pretrained_cfg(model, tag))


def _assert_offline_message(message: str, model: str, tag: str, places: dict) -> None:
    source = _source(model, tag)
    assert "\n" not in message
    assert f"CLIP weights for {model} ({tag}) are not on this machine" in message
    assert f"$TEXT2MESH_WEIGHTS={places['weights']}" in message
    # open_clip's URL cache is a place to look only for tags its registry gives a URL
    assert (str(places["home"] / ".cache" / "clip") in message) == bool(source.url)
    if source.hf_repo:
        assert f"{places['hub']} ({source.hf_repo})" in message
    assert "--clip-weights FILE" in message and message.endswith("--encoder demo")


def test_offline_error_for_the_default_model_is_fast_and_complete(places):
    started = time.monotonic()
    with pytest.raises(EncoderError) as info:
        load_encoder()  # ViT-B-32 / openai, with the network refused
    assert time.monotonic() - started < 10
    message = str(info.value)
    _assert_offline_message(message, "ViT-B-32", "openai", places)
    source = _source("ViT-B-32", "openai")
    assert "huggingface.co is unreachable" in message if source.hf_repo else "azureedge.net is unreachable" in message
    if source.url:  # older open_clip releases point the openai tags at OpenAI's own URLs
        assert f"download {source.url} into {places['weights']}" in message
    else:
        assert f"from https://huggingface.co/{source.hf_repo} into {places['weights']} as ViT-B-32-openai." in message


@pytest.mark.slow
def test_hanging_name_lookup_still_fails_within_seconds(places, monkeypatch):
    def hang(*args, **kwargs):
        time.sleep(30)
        raise OSError("late")

    monkeypatch.setattr(socket, "create_connection", hang)
    started = time.monotonic()
    with pytest.raises(EncoderError, match="unreachable"):
        load_encoder("ViT-B-32", "openai")
    assert time.monotonic() - started < 10
    monkeypatch.setattr(weights_module, "_PROBE_TIMEOUT_S", 0.2)  # the bound is the probe's timeout
    started = time.monotonic()
    assert not weights_module.network_available("example.org")
    assert time.monotonic() - started < 2


@pytest.mark.parametrize("variable", ["HF_HUB_OFFLINE", "TEXT2MESH_OFFLINE"])
def test_offline_flags_skip_the_network_probe(places, monkeypatch, variable):
    probes = []

    def record(*args, **kwargs):
        probes.append(args)
        raise OSError("refused")

    monkeypatch.setattr(socket, "create_connection", record)
    monkeypatch.setenv(variable, "1")
    with pytest.raises(EncoderError, match=rf"downloads are off \(\${variable} is set\)"):
        load_encoder("ViT-B-32", "openai")
    assert probes == []


def test_hub_only_tags_say_where_to_download(places):
    with pytest.raises(EncoderError) as info:
        load_encoder("ViT-B-32", "laion2b_s34b_b79k")
    message = str(info.value)
    assert "\n" not in message and "CLIP weights for ViT-B-32 (laion2b_s34b_b79k) are not on this machine" in message
    assert f"{places['hub']} (laion/CLIP-ViT-B-32-laion2B-s34B-b79K)" in message
    assert "from https://huggingface.co/laion/CLIP-ViT-B-32-laion2B-s34B-b79K into" in message
    assert "as ViT-B-32-laion2b_s34b_b79k.bin" in message and message.endswith("--encoder demo")


@pytest.mark.parametrize("place", ["env_url_name", "env_tag_name", "clip_cache", "hf_cache", "hf_cache_safetensors"])
def test_each_place_is_found_and_loaded(places, tiny_tag, tiny_quick_gelu_state, place):
    model, state = tiny_quick_gelu_state
    target = {
        "env_url_name": lambda: places["weights"] / "t2m-tiny.pt",
        "env_tag_name": lambda: places["weights"] / f"{tiny_tag}-{TAG}.pt",
        "clip_cache": lambda: places["home"] / ".cache" / "clip" / "t2m-tiny.pt",
        "hf_cache": lambda: _hf_cache_file(places["hub"], "t2m-org/t2m-tiny-clip", "open_clip_pytorch_model.bin"),
        "hf_cache_safetensors": lambda: _hf_cache_file(places["hub"], "t2m-org/t2m-tiny-clip",
                                                       "open_clip_model.safetensors"),
    }[place]()
    target.parent.mkdir(parents=True, exist_ok=True)
    if target.suffix == ".safetensors":
        from safetensors.torch import save_file

        save_file({k: v.contiguous() for k, v in state.items()}, str(target))
    else:
        torch.save(state, target)
    encoder = load_encoder(tiny_tag, TAG)
    assert os.path.samefile(encoder.source, target)
    assert encoder.mean == (0.5, 0.5, 0.5) and encoder.std == (0.25, 0.25, 0.25)  # the tag's constants
    images = torch.rand(2, 3, 64, 64)
    with torch.no_grad():
        expected = model.encode_image((images - 0.5) / 0.25)  # QuickGELU from the tag
        torch.testing.assert_close(encoder.encode_image(images), expected, atol=1e-5, rtol=0)


def test_text2mesh_weights_comes_first(places, tiny_tag):
    for path in (places["weights"] / "t2m-tiny.pt", places["home"] / ".cache" / "clip" / "t2m-tiny.pt"):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"x")
    source = weight_source(tiny_tag, TAG, {"url": TINY_URL, "hf_hub": TINY_HUB})
    assert find_local_weights(source) == places["weights"] / "t2m-tiny.pt"


def test_download_runs_only_when_online(places, tiny_tag, monkeypatch, tmp_path):
    from open_clip import pretrained

    downloaded = tmp_path / "downloaded.pt"
    downloaded.write_bytes(b"weights")
    calls = []
    monkeypatch.setattr(weights_module, "network_available", lambda host, **kwargs: calls.append(host) or True)
    monkeypatch.setattr(pretrained, "download_pretrained", lambda cfg, **kwargs: str(downloaded))
    source = weight_source(tiny_tag, TAG, pretrained.get_pretrained_cfg(tiny_tag, TAG))
    assert resolve_weights(source) == downloaded
    assert calls == ["huggingface.co"]


def test_failed_download_is_one_line(places, tiny_tag, monkeypatch):
    from open_clip import pretrained

    def fail(cfg, **kwargs):
        raise ConnectionError("HTTP 403: Forbidden\nlong server page")

    monkeypatch.setattr(weights_module, "network_available", lambda host, **kwargs: True)
    monkeypatch.setattr(pretrained, "download_pretrained", fail)
    with pytest.raises(EncoderError, match=r"the download failed \(HTTP 403: Forbidden\); looked in") as info:
        load_encoder(tiny_tag, TAG)
    assert "\n" not in str(info.value)


def test_network_probe_reports_reachability(monkeypatch):
    class Connection:
        def __enter__(self):
            return self

        def __exit__(self, *args):
            return False

    monkeypatch.setattr(socket, "create_connection", lambda *a, **k: Connection())
    assert weights_module.network_available("example.org")
    def down(*args, **kwargs):
        raise OSError("down")

    monkeypatch.setattr(socket, "create_connection", down)
    assert not weights_module.network_available("example.org")


@pytest.mark.slow
def test_offline_in_a_fresh_process_prints_one_line_and_writes_nothing(tmp_path):
    """The whole path a command takes, imports included, with no weights and no network.

    The probe's own bound is tested above; the wall time of this path (dominated by importing torch
    and open_clip) is measured by bench/encoder.py, and the timeout here only guards against hangs.
    """
    script = textwrap.dedent("""
        import socket, sys
        def refuse(*args, **kwargs):
            raise OSError("network unreachable")
        socket.create_connection = refuse
        socket.socket.connect = refuse
        from text2mesh.encoders import load_encoder
        from text2mesh.errors import Text2MeshError
        try:
            load_encoder("ViT-B-32", "openai")
        except Text2MeshError as error:
            print(f"error: {error}", file=sys.stderr)
            sys.exit(1)
    """)
    env = {k: v for k, v in os.environ.items() if not k.endswith("_OFFLINE")}
    env.update(HOME=str(tmp_path), TEXT2MESH_WEIGHTS=str(tmp_path / "w"), HF_HOME=str(tmp_path / "hf"),
               PYTHONPATH=os.getcwd())
    result = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=60)
    assert result.returncode == 1, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: CLIP weights for ViT-B-32 (openai)"), result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # nothing written
