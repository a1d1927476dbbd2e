"""Finding pretrained CLIP weights on disk, downloading them when online, failing fast when not.

Where a tag's weights are looked for, in order:

1. ``$TEXT2MESH_WEIGHTS`` (a directory): the file name of the tag's download URL (``ViT-B-32.pt``
   for OpenAI's ViT-B/32) or ``<model>-<tag>.{safetensors,pt,pth,bin}``;
2. open_clip's download cache: ``~/.cache/clip`` for URL downloads and the Hugging Face hub cache
   for hub downloads.

If none holds them, the weights are downloaded through open_clip, but only after a quick check
that the network is reachable (a few seconds at most): offline, the caller gets one
:class:`~text2mesh.errors.EncoderError` line that says where we looked and how to get the file.
"""

from __future__ import annotations

import os
import socket
import threading
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlparse

from text2mesh.errors import EncoderError

__all__ = ["WEIGHTS_ENV", "OFFLINE_ENVS", "WeightSource", "weight_source", "find_local_weights",
           "network_available", "resolve_weights"]

WEIGHTS_ENV = "TEXT2MESH_WEIGHTS"
# Any of these set to a true value means "do not touch the network".
OFFLINE_ENVS = ("TEXT2MESH_OFFLINE", "HF_HUB_OFFLINE", "TRANSFORMERS_OFFLINE")
_SUFFIXES = (".safetensors", ".pt", ".pth", ".bin")
_PROBE_TIMEOUT_S = 3.0
_HF_DEFAULT_FILES = ("open_clip_model.safetensors", "open_clip_pytorch_model.bin")


@dataclass(frozen=True)
class WeightSource:
    """Where a pretrained tag's weights come from.

    Attributes:
        model: open_clip model name, e.g. "ViT-B-32".
        tag: pretrained tag, e.g. "openai".
        url: direct download URL ("" when the tag is only on the Hugging Face hub).
        hf_repo: Hugging Face hub repository ("" when none).
        hf_files: candidate file names inside ``hf_repo``, preferred first.
    """

    model: str
    tag: str
    url: str
    hf_repo: str
    hf_files: tuple[str, ...]

    def file_names(self) -> list[str]:
        """File names accepted in ``$TEXT2MESH_WEIGHTS``, preferred first."""
        names = [os.path.basename(urlparse(self.url).path)] if self.url else []
        names += [f"{self.model}-{self.tag}{suffix}" for suffix in _SUFFIXES]
        return names


def weight_source(model: str, tag: str, tag_config: dict) -> WeightSource:
    """Describe where open_clip's ``tag_config`` (from ``get_pretrained_cfg``) downloads from."""
    url = tag_config.get("url", "") or ""
    hf_repo, hf_files = "", ()
    hub = tag_config.get("hf_hub", "") or ""
    if hub:
        # open_clip's convention: "org/repo/file" names a file, "org/repo/" the default file.
        hf_repo, filename = os.path.split(hub)
        if filename:
            stem, suffix = os.path.splitext(filename)
            hf_files = (stem + ".safetensors", filename) if suffix in (".bin", ".pth") else (filename,)
        else:
            hf_files = _HF_DEFAULT_FILES
    return WeightSource(model, tag, url, hf_repo, hf_files)


def _clip_cache_dir() -> Path:
    # open_clip's URL downloads land here (its default cache_dir).
    return Path(os.path.expanduser("~/.cache/clip"))


def _hf_cache_dir() -> Path:
    # deferred: only open_clip's weight cache needs it, and open_clip imports it anyway
    from huggingface_hub import constants

    return Path(constants.HF_HUB_CACHE)


def _places(source: WeightSource) -> list[str]:
    places = []
    directory = os.environ.get(WEIGHTS_ENV)
    places.append(f"${WEIGHTS_ENV}={directory}" if directory else f"${WEIGHTS_ENV} (not set)")
    if source.url:
        places.append(str(_clip_cache_dir()))
    if source.hf_repo:
        places.append(f"{_hf_cache_dir()} ({source.hf_repo})")
    return places


def find_local_weights(source: WeightSource) -> Path | None:
    """Return the path of the tag's weights if a local copy exists, else None. Never networks."""
    directory = os.environ.get(WEIGHTS_ENV)
    if directory:
        for name in source.file_names():
            candidate = Path(directory).expanduser() / name
            if candidate.is_file():
                return candidate
    if source.url:
        candidate = _clip_cache_dir() / os.path.basename(urlparse(source.url).path)
        if candidate.is_file():
            return candidate
    if source.hf_repo:
        # deferred: only open_clip's weight cache needs it, and open_clip imports it anyway
        from huggingface_hub import try_to_load_from_cache

        for filename in source.hf_files:
            found = try_to_load_from_cache(source.hf_repo, filename, cache_dir=str(_hf_cache_dir()))
            if isinstance(found, str) and os.path.isfile(found):
                return Path(found)
    return None


def _offline_by_env() -> str | None:
    for name in OFFLINE_ENVS:
        if os.environ.get(name, "").strip().lower() in ("1", "true", "yes", "on"):
            return name
    return None


def network_available(host: str, port: int = 443, timeout: float | None = None) -> bool:
    """True when a TCP connection to ``host:port`` opens within ``timeout`` seconds.

    The probe runs in a daemon thread so that a hanging name lookup (which ignores socket
    timeouts) cannot stall the caller for longer than ``timeout`` (default: a few seconds).
    """
    timeout = _PROBE_TIMEOUT_S if timeout is None else timeout
    result: list[bool] = []

    def probe() -> None:
        try:
            with socket.create_connection((host, port), timeout=timeout):
                result.append(True)
        except OSError:
            result.append(False)

    thread = threading.Thread(target=probe, name="text2mesh-network-probe", daemon=True)
    thread.start()
    thread.join(timeout)
    return bool(result and result[0])


def _download_host(source: WeightSource) -> str:
    # open_clip prefers the hub when a tag has both, as long as huggingface_hub is installed.
    if source.hf_repo:
        return urlparse(os.environ.get("HF_ENDPOINT", "https://huggingface.co")).hostname or "huggingface.co"
    return urlparse(source.url).hostname or ""


def _missing_message(source: WeightSource, why: str, flag: str = "--encoder") -> str:
    target = os.environ.get(WEIGHTS_ENV) or "a directory named by $" + WEIGHTS_ENV
    if source.url:
        fetch = f"download {source.url} into {target}"
    else:
        fetch = f"download {source.hf_files[-1]} from https://huggingface.co/{source.hf_repo} into {target} " \
                f"as {source.model}-{source.tag}{os.path.splitext(source.hf_files[-1])[1]}"
    local = " (or pass --clip-weights FILE)" if flag == "--encoder" else ""
    return (f"CLIP weights for {source.model} ({source.tag}) are not on this machine and {why}; "
            f"looked in {', '.join(_places(source))}; to get them, {fetch}{local}, "
            f"or use the built-in offline encoder with {flag} demo")


def resolve_weights(source: WeightSource, flag: str = "--encoder") -> Path:
    """Return a local file with the tag's weights, downloading through open_clip when online.

    ``flag`` is the option that chose the encoder, for the message when the weights are missing.

    Raises:
        EncoderError: not found locally and the network is off or the download failed.
    """
    found = find_local_weights(source)
    if found is not None:
        return found
    offline_flag = _offline_by_env()
    if offline_flag:
        raise EncoderError(_missing_message(source, f"downloads are off (${offline_flag} is set)", flag))
    host = _download_host(source)
    if not host or not network_available(host):
        raise EncoderError(_missing_message(source, f"cannot be downloaded ({host or 'no URL'} is unreachable)", flag))
    # deferred: open_clip takes about 5 s to import; only loading a CLIP model needs it
    from open_clip.pretrained import download_pretrained, get_pretrained_cfg

    try:
        path = download_pretrained(get_pretrained_cfg(source.model, source.tag))
    except Exception as error:  # network errors of urllib, requests and huggingface_hub alike
        reason = (str(error).strip().splitlines() or [type(error).__name__])[0][:160]
        raise EncoderError(_missing_message(source, f"the download failed ({reason})", flag)) from None
    if not path or not os.path.isfile(path):
        raise EncoderError(_missing_message(source, "the download produced no file", flag))
    return Path(path)
