"""Network errors and timeouts reach the caller as ``Unreachable`` after the retries a call can
bear, never as raw ``requests`` exceptions: against a closed port (nothing listens), and against
a port that takes the connection and never answers (the request has left; only what may be done
twice is sent again). No server is needed; the timings are bounded by a tiny backoff."""

from __future__ import annotations

import socket
import time

import pytest
import requests

from hausr_client import Client, HausrError, Policy, Unreachable


@pytest.fixture
def closed_port():
    """A port nothing listens on: bound once to be free, then closed."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    return f"http://127.0.0.1:{port}"


@pytest.fixture
def silent_port():
    """A port that completes the handshake (the kernel's backlog) and never answers."""
    listener = socket.create_server(("127.0.0.1", 0), backlog=16)
    yield f"http://127.0.0.1:{listener.getsockname()[1]}"
    listener.close()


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


def test_a_timeout_retries_reads_but_not_a_write_that_left(silent_port):
    client = Client(silent_port, timeout=0.2, network_retries=2, max_backoff=0.01)
    with pytest.raises(Unreachable) as read:
        client.job("00000000-0000-0000-0000-000000000000")
    assert read.value.attempts == 3 and "no answer within" in read.value.detail
    assert isinstance(read.value.cause, requests.Timeout)
    # The request reached the other end: a job may have been queued, so it is not sent again.
    with pytest.raises(Unreachable) as write:
        client.submit({"kind": "train"})
    assert write.value.attempts == 1
