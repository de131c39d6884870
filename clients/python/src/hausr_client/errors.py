"""The client's typed errors: every failure a caller sees is one of these, never a raw
``requests`` exception, so a robot's loop needs one ``except HausrError``."""

from __future__ import annotations

from typing import Any, Dict, Optional

import requests


class HausrError(Exception):
    """A request the server refused or failed; ``detail`` is its problem+json detail."""

    def __init__(self, status: int, detail: str, problem: Optional[Dict[str, Any]] = None):
        super().__init__(f"{status}: {detail}" if status else detail)
        self.status = status
        self.detail = detail
        self.problem = problem or {}


class BadRequest(HausrError):
    """400, 413, 415: the request is malformed."""


class Unauthorized(HausrError):
    """401: a token is needed (``token=``, else ``HAUSR_API_TOKEN``) or wrong."""


class NotFound(HausrError):
    """404: no such checkpoint, alias or route."""


class EpisodeLost(NotFound):
    """404 on a step: the server does not know the episode (recovered from by ``act``)."""


class Conflict(BadRequest):
    """409: the change contradicts the server's state (a job already ended, a scene in use)."""


class Unprocessable(HausrError):
    """422: well formed but impossible (a wrong frame size, an unknown checkpoint or goal)."""


class GoalRefused(Unprocessable):
    """422 from ``POST /scenes/{id}/goals``: the photo matches no state of the room closely
    enough, or two states equally; ``detail`` gives the nearest state and its distance."""


class ServerBusy(HausrError):
    """503 after every retry: the model's queue stayed full."""


class ServerError(HausrError):
    """5xx other than 503."""


class IncompatibleServer(HausrError):
    """The server's version or preprocessing is not one this client speaks."""


class Unreachable(HausrError):
    """The server could not be reached or did not answer in time, after every retry the call
    allows; ``attempts`` says how many were made and ``cause`` is the last network error."""

    def __init__(self, detail: str, attempts: int, cause: Optional[BaseException] = None):
        super().__init__(0, detail)
        self.attempts = attempts
        self.cause = cause


class CameraMismatch(HausrError, ValueError):
    """A frame that does not fit the checkpoint's camera contract (aspect ratio, field of
    view), refused on the robot before it is sent; ``detail`` says what differs."""

    def __init__(self, detail: str):
        super().__init__(0, detail)


class JobFailed(HausrError):
    """A job (capture build, training, evaluation) ended failed or cancelled; ``detail`` is the
    job's error, ``job`` its last state."""

    def __init__(self, detail: str, job: Dict[str, Any]):
        super().__init__(0, detail)
        self.job = job


class CaptureFailed(JobFailed):
    """The capture could not be built into a scene; ``detail`` is the build's reason."""


def from_response(response: requests.Response, episode_step: bool = False) -> HausrError:
    """The typed error for a refused or failed answer."""
    try:
        problem = response.json()
        detail = str(problem.get("detail", response.text))
    except ValueError:
        problem, detail = {}, response.text
    status = response.status_code
    kind: type
    if status == 404:
        kind = EpisodeLost if episode_step else NotFound
    elif status == 401:
        kind = Unauthorized
    elif status == 409:
        kind = Conflict
    elif status == 422:
        kind = Unprocessable
    elif status == 503:
        kind = ServerBusy
    elif status >= 500:
        kind = ServerError
    else:
        kind = BadRequest
    return kind(status, detail, problem)
