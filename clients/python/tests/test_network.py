"""Network errors and timeouts reach the caller as ``Unreachable`` after the retries a call can
bear, never as raw ``requests`` exceptions: against a closed port (nothing listens), and against
a port that takes the connection and never answers (the request has left; only what may be done
twice, or carries an idempotency key, is sent again). No server is needed; the timings are
bounded by a tiny backoff."""

from __future__ import annotations

import socket
import threading
import time
from typing import List

import pytest
import requests

from hausr_client import Client, HausrError, Policy, Unreachable
from hausr_client.transport import UNSENT


@pytest.fixture
def closed_port():
    """A port nothing listens on: bound once to be free, then closed."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    return f"http://127.0.0.1:{port}"


class Silent:
    """A port that takes each connection, reads what is sent and never answers."""

    def __init__(self):
        self.listener = socket.create_server(("127.0.0.1", 0), backlog=16)
        self.url = f"http://127.0.0.1:{self.listener.getsockname()[1]}"
        self.received: List[bytes] = []
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                connection, _ = self.listener.accept()
            except OSError:
                return
            threading.Thread(target=self._read, args=(connection,), daemon=True).start()

    def _read(self, connection: socket.socket) -> None:
        data = b""
        with connection:
            while b"\r\n\r\n" not in data:
                chunk = connection.recv(65536)
                if not chunk:
                    return
                data += chunk
            self.received.append(data)
            connection.recv(65536)  # until the client gives up and closes

    def keys(self) -> List[str]:
        found = []
        for request in self.received:
            for line in request.decode("latin-1").split("\r\n"):
                if line.lower().startswith("idempotency-key:"):
                    found.append(line.split(":", 1)[1].strip())
        return found


@pytest.fixture
def silent_port():
    silent = Silent()
    yield silent
    silent.listener.close()


def test_a_closed_port_is_retried_with_backoff_then_unreachable(closed_port):
    client = Client(closed_port, network_retries=3, max_backoff=0.05)
    started = time.monotonic()
    with pytest.raises(Unreachable) as error:
        client.health()
    elapsed = time.monotonic() - started
    assert error.value.attempts == 4 and client.http.network_retried == 3
    assert isinstance(error.value, HausrError) and not isinstance(error.value, requests.RequestException)
    assert isinstance(error.value.cause, requests.ConnectionError)
    assert "refused" in error.value.detail and "/healthz" in error.value.detail
    # Backoff doubles from 0.1 s and is capped at max_backoff: three waits of 0.05 s.
    assert 0.15 <= elapsed < 5


def test_a_write_that_never_left_is_retried(closed_port):
    # A refused connection sent nothing, so queuing the job again cannot queue it twice.
    client = Client(closed_port, network_retries=2, max_backoff=0.01)
    with pytest.raises(Unreachable) as error:
        client.submit({"kind": "train"})
    assert error.value.attempts == 3


def test_the_policy_raises_unreachable(closed_port):
    with pytest.raises(Unreachable):
        Policy(closed_port, scene="00000000-0000-0000-0000-000000000000", goal=0,
               network_retries=1, max_backoff=0.01)


def test_a_timeout_retries_reads_and_keyed_writes_but_not_another_write_that_left(silent_port):
    client = Client(silent_port.url, timeout=0.2, network_retries=2, max_backoff=0.01)
    with pytest.raises(Unreachable) as read:
        client.job("00000000-0000-0000-0000-000000000000")
    assert read.value.attempts == 3 and "no answer within" in read.value.detail
    assert isinstance(read.value.cause, requests.Timeout)
    # A job is queued with a key, the same on every try: the server answers a repeat with the
    # job the first try queued.
    with pytest.raises(Unreachable) as submitted:
        client.submit({"kind": "train"})
    assert submitted.value.attempts == 3
    keys = silent_port.keys()
    assert len(keys) == 3 and len(set(keys)) == 1, keys
    # A write without a key reached the other end and may have done its work: not sent again.
    with pytest.raises(Unreachable) as write:
        client.http.request("POST", "/scenes/00000000-0000-0000-0000-000000000000/goals",
                            json={"state": 0}, network=UNSENT)
    assert write.value.attempts == 1
    # Each call has a key of its own.
    with pytest.raises(Unreachable):
        client.submit({"kind": "train"})
    assert len(set(silent_port.keys())) == 2
