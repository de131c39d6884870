"""A robot's client for hausr's ``POST /act``.

``Policy`` holds one episode on the server: the first step sends the goal and the robot's
first frame (which stands for the whole window, as training fills it), every later step sends
only the newest frame. Frames are preprocessed here exactly as training preprocessed its views
(Rec. 601 luma, then the whole frame squashed to R x R with a bilinear filter whose support
widens with the downscale), so only ``R*R`` bytes go over the wire per step.

Errors are typed (``HausrError`` and its subclasses) and carry the server's problem+json
``detail``. A ``503`` is retried after its ``Retry-After`` with a bounded backoff; a ``4xx`` is
never retried, except that an episode the server no longer knows (``404``: idle too long, a
restart, another replica) is started again from the window the client keeps.
"""

from __future__ import annotations

import base64
import io
import os
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Union

import numpy as np
import requests
from PIL import Image

__version__ = "0.1.0"
__all__ = [
    "Policy",
    "Step",
    "Navigation",
    "navigate",
    "preprocess",
    "HausrError",
    "BadRequest",
    "Unauthorized",
    "NotFound",
    "EpisodeLost",
    "Unprocessable",
    "ServerBusy",
    "ServerError",
    "IncompatibleServer",
]

#: The server versions (major.minor) this client speaks to.
SUPPORTED_SERVERS = ("0.1",)
#: The preprocessing version this client reproduces (docs/serving.md, "The camera contract").
PREPROCESSING_VERSION = 2
ACTIONS = ("move_forward", "move_backward", "turn_left", "turn_right")
STACK = 4

Frame = Union[np.ndarray, Image.Image]


class HausrError(Exception):
    """A request the server refused or failed; ``detail`` is its problem+json detail."""

    def __init__(self, status: int, detail: str, problem: Optional[Dict[str, Any]] = None):
        super().__init__(f"{status}: {detail}")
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


class Unprocessable(HausrError):
    """422: well formed but impossible (a wrong frame size, an unknown checkpoint or goal)."""


class ServerBusy(HausrError):
    """503 after every retry: the model's queue stayed full."""


class ServerError(HausrError):
    """5xx other than 503."""


class IncompatibleServer(HausrError):
    """The server's version or preprocessing is not one this client speaks."""


def _error(response: requests.Response, episode_step: bool = False) -> HausrError:
    try:
        problem = response.json()
        detail = str(problem.get("detail", response.text))
    except ValueError:
        problem, detail = {}, response.text
    status = response.status_code
    if status == 404:
        kind: type = EpisodeLost if episode_step else NotFound
    elif status == 401:
        kind = Unauthorized
    elif status == 422:
        kind = Unprocessable
    elif status == 503:
        kind = ServerBusy
    elif status >= 500:
        kind = ServerError
    else:
        kind = BadRequest
    return kind(status, detail, problem)


def preprocess(frame: Frame, resolution: int) -> bytes:
    """A camera frame (an ``H x W x 3`` RGB or ``H x W`` gray uint8 array, or a PIL image) as the
    model's input: ``resolution**2`` bytes of 8-bit gray, row-major.

    Pillow's ``L`` conversion is Rec. 601 luma in the fixed point hausr uses
    (``(19595 R + 38470 G + 7471 B + 32768) >> 16``), and its ``BILINEAR`` resize (without
    ``reducing_gap``) is the convolution whose support widens with the downscale that training
    uses; the aspect ratio is not kept, as training squashes its views."""
    if isinstance(frame, np.ndarray):
        array = np.ascontiguousarray(frame)
        if array.dtype != np.uint8:
            raise ValueError(f"a frame must be uint8, got {array.dtype}")
        if array.ndim == 3 and array.shape[2] == 4:
            array = np.ascontiguousarray(array[:, :, :3])
        if array.ndim == 2:
            image = Image.fromarray(array, "L")
        elif array.ndim == 3 and array.shape[2] == 3:
            image = Image.fromarray(array, "RGB")
        else:
            raise ValueError(f"a frame must be H x W or H x W x 3, got shape {array.shape}")
    elif isinstance(frame, Image.Image):
        image = frame
    else:
        raise TypeError(f"a frame is a numpy array or a PIL image, got {type(frame).__name__}")
    if image.mode != "L":
        image = image.convert("RGB").convert("L")
    if image.size != (resolution, resolution):
        image = image.resize((resolution, resolution), Image.BILINEAR)
    return image.tobytes()


def _png(gray: bytes, resolution: int) -> str:
    out = io.BytesIO()
    Image.frombytes("L", (resolution, resolution), gray).save(out, format="PNG")
    return base64.b64encode(out.getvalue()).decode()


@dataclass
class Step:
    """One answer of the policy."""

    probabilities: List[float]
    action: str
    value: float
    arrived: bool
    #: The probability that the robot is at its goal, and the threshold ``arrived`` uses.
    arrival_probability: float
    arrival_threshold: float
    checkpoint: str
    episode: Optional[str]
    raw: Dict[str, Any] = field(repr=False, default_factory=dict)


@dataclass
class Navigation:
    """What ``navigate`` did."""

    arrived: bool
    steps: int
    actions: List[str]
    last: Optional[Step]


class Policy:
    """One robot's policy on a hausr server, holding an episode.

    Name the model by ``checkpoint`` (an id), ``alias`` (``PUT /aliases/{name}``) or ``scene``
    (its newest trained checkpoint); ``goal`` is an image (numpy array or PIL image), a state
    number of the scene (``int``) or a goal id (``str``). ``retries`` bounds the retries of a
    busy server, ``max_backoff`` (seconds) the wait between two. ``token`` defaults to the
    ``HAUSR_API_TOKEN`` environment variable."""

    def __init__(
        self,
        server: str,
        *,
        checkpoint: Optional[str] = None,
        alias: Optional[str] = None,
        scene: Optional[str] = None,
        goal: Union[Frame, int, str, None] = None,
        token: Optional[str] = None,
        timeout: float = 10.0,
        retries: int = 6,
        max_backoff: float = 2.0,
        sample: bool = False,
        session: Optional[requests.Session] = None,
    ):
        if checkpoint is not None and alias is not None:
            raise ValueError("give checkpoint or alias, not both")
        if checkpoint is None and alias is None and scene is None:
            raise ValueError("name the model: checkpoint=, alias= or scene=")
        self.server = server.rstrip("/")
        self.model = checkpoint if checkpoint is not None else alias
        self.scene = scene
        self.timeout = timeout
        self.retries = retries
        self.max_backoff = max_backoff
        self.sample = sample
        # One connection, kept alive across steps.
        self.session = session or requests.Session()
        # As `hausr robot` and `hausr serve` read it.
        token = token if token is not None else os.environ.get("HAUSR_API_TOKEN")
        if token:
            self.session.headers["Authorization"] = f"Bearer {token}"
        self.session.headers["Content-Type"] = "application/json"
        self.retried = 0
        self.recovered = 0
        self._latencies: List[float] = []
        self._episode: Optional[str] = None
        self._window: List[bytes] = []
        self.checkpoint: Optional[str] = None
        self.resolution: Optional[int] = None
        self.contract: Optional[Dict[str, Any]] = None
        health = self._request("GET", "/healthz")
        self.server_version = str(health.get("version", ""))
        if ".".join(self.server_version.split(".")[:2]) not in SUPPORTED_SERVERS:
            raise IncompatibleServer(
                0,
                f"server version {self.server_version!r}; this client (hausr-client {__version__}) speaks to {', '.join(SUPPORTED_SERVERS)}.x",
            )
        if self.model is not None:
            self._describe(self.model)
        self._goal_spec: Any = None
        self._goal_source: Union[Frame, int, str, None] = goal

    # HTTP ------------------------------------------------------------------------------------

    def _request(self, method: str, path: str, body: Optional[Dict[str, Any]] = None,
                 episode_step: bool = False) -> Dict[str, Any]:
        attempt = 0
        while True:
            started = time.perf_counter()
            response = self.session.request(
                method, self.server + path, json=body, timeout=self.timeout
            )
            elapsed = time.perf_counter() - started
            if response.status_code < 400:
                if path == "/act":
                    self._latencies.append(elapsed * 1e3)
                return response.json() if response.content else {}
            if response.status_code != 503 or attempt >= self.retries:
                raise _error(response, episode_step)
            # Busy: wait what the server asks, doubling from 50 ms, never over max_backoff.
            try:
                asked = float(response.headers.get("Retry-After", "0"))
            except ValueError:
                asked = 0.0
            time.sleep(min(self.max_backoff, max(asked, 0.05 * 2**attempt)))
            attempt += 1
            self.retried += 1

    def _describe(self, model: str) -> None:
        detail = self._request("GET", f"/checkpoints/{model}")
        contract = detail.get("camera_contract", {})
        version = contract.get("preprocessing_version", PREPROCESSING_VERSION)
        if version != PREPROCESSING_VERSION:
            raise IncompatibleServer(
                0,
                f"checkpoint {detail['id']} takes frames of preprocessing version {version}; this client makes version {PREPROCESSING_VERSION}",
            )
        self.checkpoint = detail["id"]
        self.resolution = int(detail["resolution"])
        self.contract = contract

    # The episode -----------------------------------------------------------------------------

    def reset(self, goal: Union[Frame, int, str, None] = None) -> None:
        """Ends the episode; the next ``act`` starts a new one (towards ``goal`` if given)."""
        self._episode = None
        self._window = []
        if goal is not None:
            self._goal_source = goal
            self._goal_spec = None

    def _goal(self) -> Any:
        if self._goal_spec is None:
            goal = self._goal_source
            if goal is None:
                raise ValueError("no goal: give goal= to Policy or reset")
            if isinstance(goal, bool):
                raise TypeError("a goal is an image, a state number or a goal id")
            if isinstance(goal, int):
                self._goal_spec = {"state": goal}
            elif isinstance(goal, str):
                self._goal_spec = {"goal_id": goal}
            else:
                assert self.resolution is not None
                # Preprocessed here as frames are, sent once per episode as a small PNG.
                self._goal_spec = {"image": _png(preprocess(goal, self.resolution), self.resolution)}
        return self._goal_spec

    def act(self, frame: Frame) -> Step:
        """The policy's answer for the robot's newest camera frame."""
        if self.resolution is None:
            # Named by scene only: the first answer names the checkpoint.
            self._bootstrap(frame)
        assert self.resolution is not None
        gray = preprocess(frame, self.resolution)
        self._window = (self._window + [gray])[-STACK:]
        if self._episode is not None:
            body: Dict[str, Any] = {"episode": self._episode, "frame_raw": _b64(gray)}
            if self.sample:
                body["sample"] = True
            try:
                return self._answer(self._request("POST", "/act", body, episode_step=True))
            except EpisodeLost:
                # Another replica, a restart or an idle timeout: start again from the window.
                self.recovered += 1
                self._episode = None
        return self._answer(self._request("POST", "/act", self._start_body()))

    def _start_body(self) -> Dict[str, Any]:
        body: Dict[str, Any] = {"episode": "new", "goal": self._goal()}
        if self.model is not None:
            # The id or alias as given: the answer then says why its checkpoint answered.
            body["checkpoint"] = self.model
        if self.scene is not None:
            body["scene"] = self.scene
        if len(self._window) == STACK:
            body["frames_raw"] = _b64(b"".join(self._window))
        elif len(self._window) == 1:
            body["frame_raw"] = _b64(self._window[0])
        else:
            # Fewer than four frames: the oldest repeated, as the first-frame rule fills it.
            first = self._window[0]
            window = [first] * (STACK - len(self._window)) + self._window
            body["frames_raw"] = _b64(b"".join(window))
        if self.sample:
            body["sample"] = True
        return body

    def _bootstrap(self, frame: Frame) -> None:
        # The scene's newest checkpoint is only known by asking; its resolution then by its
        # description. The answer of this probe is not used: the episode starts after.
        answer = self._request("POST", "/act", {
            "scene": self.scene, "goal": self._goal_bootstrap(),
            "frame": _png_any(frame),
        })
        self._describe(answer["checkpoint"])

    def _goal_bootstrap(self) -> Any:
        goal = self._goal_source
        if isinstance(goal, (int, str)) and not isinstance(goal, bool):
            return {"state": goal} if isinstance(goal, int) else {"goal_id": goal}
        if goal is None:
            raise ValueError("no goal: give goal= to Policy or reset")
        return {"image": _png_any(goal)}

    def _answer(self, answer: Dict[str, Any]) -> Step:
        self._episode = answer.get("episode")
        self.checkpoint = answer["checkpoint"]
        arrival = answer.get("arrival", {})
        return Step(
            probabilities=[float(p) for p in answer["probabilities"]],
            action=answer["action"],
            value=float(answer["value"]),
            arrived=bool(answer["arrived"]),
            arrival_probability=float(arrival.get("probability", float("nan"))),
            arrival_threshold=float(arrival.get("threshold", float("nan"))),
            checkpoint=answer["checkpoint"],
            episode=self._episode,
            raw=answer,
        )

    @property
    def episode(self) -> Optional[str]:
        return self._episode

    # Latency ---------------------------------------------------------------------------------

    def latency(self) -> Dict[str, float]:
        """Round-trip milliseconds of ``/act`` calls so far (each retry counted alone): p50,
        p99 (nearest rank), mean and the count."""
        samples = sorted(self._latencies)
        if not samples:
            return {"count": 0, "p50": 0.0, "p99": 0.0, "mean": 0.0}

        def rank(q: float) -> float:
            index = max(1, min(len(samples), int(np.ceil(q * len(samples)))))
            return samples[index - 1]

        return {
            "count": len(samples),
            "p50": rank(0.5),
            "p99": rank(0.99),
            "mean": float(np.mean(samples)),
        }

    def close(self) -> None:
        self.session.close()

    def __enter__(self) -> "Policy":
        return self

    def __exit__(self, *_: object) -> None:
        self.close()


def _b64(data: bytes) -> str:
    return base64.b64encode(data).decode()


def _png_any(frame: Frame) -> str:
    if isinstance(frame, np.ndarray):
        frame = Image.fromarray(np.ascontiguousarray(frame))
    out = io.BytesIO()
    frame.save(out, format="PNG")
    return base64.b64encode(out.getvalue()).decode()


def navigate(policy: Policy, step: Callable[[Optional[str]], Frame], max_steps: int,
             first_frame: Optional[Frame] = None) -> Navigation:
    """Drives the robot until ``arrived`` or ``max_steps`` actions: ``step(action)`` moves the
    robot and returns its next camera frame (``step(None)`` returns the current frame without
    moving, used when ``first_frame`` is not given)."""
    frame = first_frame if first_frame is not None else step(None)
    actions: List[str] = []
    last: Optional[Step] = None
    while True:
        last = policy.act(frame)
        if last.arrived:
            return Navigation(True, len(actions), actions, last)
        if len(actions) >= max_steps:
            return Navigation(False, len(actions), actions, last)
        actions.append(last.action)
        frame = step(last.action)
