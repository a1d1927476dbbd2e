"""Makes an interrupted batch deterministic: each job waits, before its third iteration, until the driver cancels it.

Put on PYTHONPATH for one batch (tests/test_cli_batch.py), this runs in every process of it, the Ray
workers included. Without the wait a fast machine could finish a job between the moment the test
sees two iterations logged and the moment its Ctrl-C reaches the workers.
"""

import importlib.abc
import importlib.util
import sys
import time

GATED_STEP = 2  # 0-based: the job is held before its third iteration
LIMIT_S = 300


def _held(step_function):
    def step(*args, **kwargs):
        if kwargs.get("step") == GATED_STEP:
            import ray

            deadline = time.monotonic() + LIMIT_S
            while not ray.get_runtime_context().is_canceled() and time.monotonic() < deadline:
                time.sleep(0.02)
        return step_function(*args, **kwargs)

    return step


class _Loader(importlib.abc.Loader):
    def __init__(self, loader):
        self._loader = loader

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module):
        self._loader.exec_module(module)
        module.iteration_step = _held(module.iteration_step)


class _Finder(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name != "text2mesh.pipeline.stylize":
            return None
        sys.meta_path.remove(self)
        try:
            spec = importlib.util.find_spec(name)
        finally:
            sys.meta_path.insert(0, self)
        spec.loader = _Loader(spec.loader)
        return spec


sys.meta_path.insert(0, _Finder())
