"""HTTP to a hausr server with the retries each call can bear.

A busy server (``503``) is retried after its ``Retry-After``. A network error or timeout is
retried with exponential backoff only where doing the call twice cannot do a thing twice
(``ANY``): a read, a write that is the same however often it arrives, or a write sent with an
``Idempotency-Key`` (an upload, a job), which the server answers again with its first answer;
a key whose first try the server is still handling is a ``409`` with ``Retry-After``, waited
out like a busy server. ``UNSENT`` retries a write only when its request never reached the
server (the connection was refused or never opened). Whatever is left is raised as
``Unreachable``, never as a raw ``requests`` exception."""

from __future__ import annotations

import os
import time
import uuid
from typing import Any, Callable, Dict, Optional, Union

import requests
import urllib3

from .errors import HausrError, ServerError, Unreachable, from_response

#: Retried after any network error or timeout: reads, writes that are the same however often
#: they arrive (a goal registered twice is one goal, an alias set twice is one alias), and
#: writes sent with an ``Idempotency-Key``.
ANY = "any"
#: Retried only when the request never left this machine.
UNSENT = "unsent"
#: Never retried on a network error (an episode step: its caller recovers instead).
NEVER = "never"

NETWORK_ERRORS = (
    requests.exceptions.ConnectionError,
    requests.exceptions.Timeout,
    requests.exceptions.ChunkedEncodingError,
    requests.exceptions.ContentDecodingError,
)

Body = Union[None, bytes, Callable[[], Any]]

#: The header that makes a write safe to send again (``POST /scenes``, ``POST /jobs``).
IDEMPOTENCY_KEY = "Idempotency-Key"


def new_key() -> str:
    """A fresh idempotency key, one per logical request and kept for its retries."""
    return str(uuid.uuid4())


def never_sent(error: BaseException) -> bool:
    """Whether a network error happened before any byte of the request reached the server."""
    if isinstance(error, requests.exceptions.ConnectTimeout):
        return True
    cause = error.args[0] if error.args else None
    reason = getattr(cause, "reason", cause)
    # NameResolutionError is a NewConnectionError; both are ConnectTimeoutErrors in urllib3.
    return isinstance(reason, urllib3.exceptions.ConnectTimeoutError)


def describe(error: BaseException, timeout: float) -> str:
    """A network error in a sentence."""
    if isinstance(error, requests.exceptions.ConnectTimeout):
        return f"no connection within {timeout:g} s"
    if isinstance(error, requests.exceptions.ReadTimeout):
        return f"no answer within {timeout:g} s"
    cause = error.args[0] if error.args else None
    reason = getattr(cause, "reason", None)
    if reason is not None:
        text = str(reason)
        # urllib3 prefixes the connection's repr; the OS's reason follows the last colon.
        return text.rsplit(": ", 1)[-1] if ": " in text else text
    return str(error) or type(error).__name__


class Transport:
    """One server's HTTP: a kept-alive session, the token, and the retry rules above.

    ``retries`` bounds the retries of a busy server and ``network_retries`` those of network
    errors; ``max_backoff`` (seconds) the wait between two tries of either."""

    def __init__(
        self,
        server: str,
        *,
        token: Optional[str] = None,
        timeout: float = 10.0,
        retries: int = 6,
        network_retries: int = 4,
        max_backoff: float = 2.0,
        session: Optional[requests.Session] = None,
    ):
        self.server = server.rstrip("/")
        self.timeout = timeout
        self.retries = retries
        self.network_retries = network_retries
        self.max_backoff = max_backoff
        self.session = session or requests.Session()
        # As `hausr robot` and `hausr serve` read it.
        token = token if token is not None else os.environ.get("HAUSR_API_TOKEN")
        if token:
            self.session.headers["Authorization"] = f"Bearer {token}"
        #: Tries repeated so far: after a busy answer, and after a network error.
        self.retried = 0
        self.network_retried = 0
        #: Seconds the last answered try took, from sending to the whole answer read.
        self.last_round_trip = 0.0

    def request(
        self,
        method: str,
        path: str,
        *,
        json: Optional[Dict[str, Any]] = None,
        body: Body = None,
        headers: Optional[Dict[str, str]] = None,
        params: Optional[Dict[str, Any]] = None,
        timeout: Optional[float] = None,
        network: str = ANY,
        busy: bool = True,
        episode_step: bool = False,
    ) -> requests.Response:
        """The answer of a request, retried as ``network`` and ``busy`` allow; a refusal is
        raised as its typed error. ``body`` is bytes, or a function giving a fresh file-like
        body for each try (an upload read from disk)."""
        url = self.server + path
        wait = self.timeout if timeout is None else timeout
        busy_tries = 0
        network_tries = 0
        started = time.monotonic()
        while True:
            data = body() if callable(body) else body
            try:
                sent = time.perf_counter()
                response = self.session.request(
                    method, url, json=json, data=data, headers=headers, params=params, timeout=wait
                )
                self.last_round_trip = time.perf_counter() - sent
            except NETWORK_ERRORS as error:
                retry = network == ANY or (network == UNSENT and never_sent(error))
                if not retry or network_tries >= self.network_retries:
                    tries = network_tries + 1
                    raise Unreachable(
                        f"{method} {url}: {describe(error, wait)} "
                        f"({tries} {'try' if tries == 1 else 'tries'} in {time.monotonic() - started:.1f} s)",
                        tries,
                        error,
                    ) from error
                time.sleep(min(self.max_backoff, 0.1 * 2**network_tries))
                network_tries += 1
                self.network_retried += 1
                continue
            except requests.exceptions.RequestException as error:
                # A URL that names no server (no scheme, a bad port): nothing to retry.
                raise HausrError(0, f"{method} {url}: {error}") from error
            finally:
                if hasattr(data, "close"):
                    data.close()
            if response.status_code < 400:
                return response
            # A keyed write whose first try is still being handled is waited out as busy.
            keyed = response.status_code == 409 and IDEMPOTENCY_KEY in (headers or {}) and "Retry-After" in response.headers
            waits = (response.status_code == 503 and busy) or keyed
            if not waits or busy_tries >= self.retries:
                raise from_response(response, episode_step)
            # Busy: wait what the server asks, doubling from 50 ms, never over max_backoff.
            try:
                asked = float(response.headers.get("Retry-After", "0"))
            except ValueError:
                asked = 0.0
            time.sleep(min(self.max_backoff, max(asked, 0.05 * 2**busy_tries)))
            busy_tries += 1
            self.retried += 1

    def json(self, method: str, path: str, **kwargs: Any) -> Dict[str, Any]:
        """``request``'s answer as JSON (``{}`` for an empty body)."""
        return decode(self.request(method, path, **kwargs), method, path)

    def close(self) -> None:
        self.session.close()


def decode(response: requests.Response, method: str, path: str) -> Dict[str, Any]:
    """An answer's JSON body (``{}`` when empty); a body that is not JSON is a server error."""
    if not response.content:
        return {}
    try:
        return response.json()
    except ValueError as error:
        raise ServerError(response.status_code, f"{method} {path}: the answer is not JSON") from error
