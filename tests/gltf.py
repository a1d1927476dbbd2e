"""Khronos' glTF validator (node, installed by scripts/bootstrap.sh) as a test oracle for our GLB files."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "validate_gltf.mjs"

__all__ = ["validate_gltf"]


def validate_gltf(*paths) -> list[dict]:
    """One report per file: ``errors``, ``warnings``, ``infos`` and the error/warning ``messages``."""
    node = shutil.which("node")
    if node is None:
        pytest.fail("node is missing: install it (apt-get install -y nodejs npm) and run make setup, which "
                    "installs the glTF validator into .tools/node")
    if not (ROOT / ".tools" / "node" / "node_modules" / "gltf-validator").is_dir():
        pytest.fail("the glTF validator is not installed: run make setup (npm installs it into .tools/node)")
    done = subprocess.run([node, str(SCRIPT), *map(str, paths)], capture_output=True, text=True, timeout=120)
    reports = [json.loads(line) for line in done.stdout.splitlines() if line.startswith("{")]
    assert len(reports) == len(paths), done.stderr
    return reports
