"""StopRequest: SIGINT and SIGTERM become a flag, a second signal stops at once, handlers are restored."""

from __future__ import annotations

import os
import signal

import pytest

from text2mesh.pipeline.signals import StopRequest


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_is_a_stop_request_and_a_second_one_stops_at_once(sig):
    before = signal.getsignal(sig)
    with StopRequest() as stop:
        assert not stop.stopping
        os.kill(os.getpid(), sig)
        assert stop.stopping and stop.signal == sig
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), sig)
    assert signal.getsignal(sig) is before


def test_the_callers_request_counts_too():
    asked = []
    with StopRequest(lambda: bool(asked)) as stop:
        assert not stop.stopping
        asked.append(True)
        assert stop.stopping and stop.signal is None
