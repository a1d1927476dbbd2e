"""Headless Blender for the tests (scripts/bootstrap.sh installs Debian's Blender 3.4)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest


def run_blender(script: Path, *args: str, cwd: Path, env: dict | None = None,
                timeout: float = 120) -> subprocess.CompletedProcess:
    """Run ``script`` in a fresh headless Blender (factory settings) with ``args`` after ``--``.

    Fails the test, with the session's output, when Blender is missing or the script raises.
    """
    blender = shutil.which("blender")
    if blender is None:
        pytest.fail("blender is missing: make setup installs it (apt-get install -y blender python3-numpy)")
    done = subprocess.run([blender, "-b", "--factory-startup", "--python-exit-code", "1", "--python", str(script),
                           "--", *args], capture_output=True, text=True, timeout=timeout, cwd=cwd, env=env)
    assert done.returncode == 0, f"blender failed on {script.name}:\n{done.stdout[-4000:]}\n{done.stderr[-3000:]}"
    return done
