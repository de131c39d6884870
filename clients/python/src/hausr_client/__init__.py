"""A robot's client for hausr: ``Policy`` for ``POST /act``, ``Client`` for the path before it
(a capture becomes a scene, photos become goals, training, evaluation, an alias), and the
``hausr-client`` command that does that path in one go.

``Policy`` holds one episode on the server: the first step sends the goal and the robot's
first frame (which stands for the whole window, as training fills it), every later step sends
only the newest frame. Frames are fitted to the checkpoint's camera contract (the aspect ratio
and field of view its model was trained on: cropped when the camera's field of view is given,
refused otherwise) and preprocessed here exactly as training preprocessed its views (Rec. 601
luma, then the frame resized to R x R with a bilinear filter whose support widens with the
downscale), so only ``R*R`` bytes go over the wire per step. An image goal is registered with
the room once and refused if it matches no state.

Errors are typed (``HausrError`` and its subclasses) and carry the server's problem+json
``detail``. A ``503`` is retried after its ``Retry-After`` with a bounded backoff; network
errors and timeouts are retried with exponential backoff where a retry cannot do a thing twice,
then raised as ``Unreachable``; a ``4xx`` is never retried, except that an episode the server
no longer knows (``404``: idle too long, a restart, another replica), or a step whose answer
was lost on the network, is started again from the window the client keeps.
"""

from __future__ import annotations

import base64
import io
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Tuple, Union

import numpy as np
import requests
from PIL import Image

from . import camera
from .camera import Expectation
from .errors import (
    BadRequest,
    CameraMismatch,
    CaptureFailed,
    Conflict,
    EpisodeLost,
    GoalRefused,
    HausrError,
    IncompatibleServer,
    JobFailed,
    NotFound,
    ServerBusy,
    ServerError,
    Unauthorized,
    Unprocessable,
    Unreachable,
)
from .room import Client, Evaluation, Goal, GoalResult, Scene, StillRunning, Training, register_goal
from .transport import ANY, NEVER, Transport, decode

__version__ = "0.1.0"
__all__ = [
    "Policy",
    "Step",
    "Navigation",
    "navigate",
    "preprocess",
    "normalise",
    "Client",
    "Scene",
    "Goal",
    "Training",
    "Evaluation",
    "GoalResult",
    "HausrError",
    "BadRequest",
    "Unauthorized",
    "NotFound",
    "EpisodeLost",
    "Conflict",
    "Unprocessable",
    "GoalRefused",
    "ServerBusy",
    "ServerError",
    "IncompatibleServer",
    "Unreachable",
    "CameraMismatch",
    "JobFailed",
    "CaptureFailed",
    "StillRunning",
]

#: The server versions (major.minor) this client speaks to.
SUPPORTED_SERVERS = ("0.1",)
#: The preprocessing version this client sends (docs/serving.md, "The camera contract"): every
#: grey checkpoint takes version 2's frames on the wire, and the server normalises them itself
#: for a checkpoint of version 3.
PREPROCESSING_VERSION = 2
#: The colour frames of a checkpoint behind the pretrained encoder (``net.encoder``): RGB at
#: 96 x 96, sent as they are.
COLOUR_PREPROCESSING = 4
#: The versions of the checkpoints this client can drive, and ``preprocess()`` can make.
SERVED_PREPROCESSING = (2, 3, 4)
ACTIONS = ("move_forward", "move_backward", "turn_left", "turn_right")
STACK = 4
#: The channel orders a colour frame may come in: Pillow and most cameras give RGB, OpenCV BGR.
COLOURS = ("rgb", "bgr")

Frame = Union[np.ndarray, Image.Image]

# A frame's images (1.2 MB of RGB at 640 x 480, then its luma) are more than glibc's first
# threshold for serving an allocation from its own pages (128 KB), so until the process has
# freed a larger one, each frame's memory is mapped fresh and every page faults in: about 1.5 ms
# of a step. glibc raises that threshold to the size of the first such block freed (mallopt(3),
# M_MMAP_THRESHOLD; up to 32 MB), so one 16 MB block freed here makes every frame's memory reused
# (docs/serving.md, "The Python client's overhead"). Elsewhere than glibc it changes nothing.
np.empty(16 << 20, dtype=np.uint8)
Box = Tuple[int, int, int, int]


def frame_size(frame: Frame) -> Tuple[int, int]:
    """A frame's (width, height), checking that it is a frame at all."""
    if isinstance(frame, np.ndarray):
        if frame.dtype != np.uint8:
            raise ValueError(f"a frame must be uint8, got {frame.dtype}")
        if not (frame.ndim == 2 or (frame.ndim == 3 and frame.shape[2] in (3, 4))):
            raise ValueError(f"a frame must be H x W, H x W x 3 or H x W x 4, got shape {frame.shape}")
        return int(frame.shape[1]), int(frame.shape[0])
    if isinstance(frame, Image.Image):
        return frame.size
    raise TypeError(f"a frame is a numpy array or a PIL image, got {type(frame).__name__}")


#: Pillow's raw modes that read a numpy frame's bytes as RGB (alpha or padding dropped).
_RAW_MODES = {("rgb", 3): "RGB", ("bgr", 3): "BGR", ("rgb", 4): "RGBX", ("bgr", 4): "BGRX"}


def _image(frame: Frame, colour: str, crop: Optional[Box]) -> Image.Image:
    """The frame as a Pillow image in RGB order (or gray), cropped to ``crop``."""
    if colour not in COLOURS:
        raise ValueError(f"colour is one of {', '.join(COLOURS)}, got {colour!r}")
    frame_size(frame)
    if isinstance(frame, np.ndarray):
        array = frame
        if crop is not None:
            left, top, right, bottom = crop
            array = array[top:bottom, left:right]
        array = np.ascontiguousarray(array)
        size = (int(array.shape[1]), int(array.shape[0]))
        if array.ndim == 2:
            return Image.frombuffer("L", size, array, "raw", "L", 0, 1)
        # Pillow's unpacker turns BGR around and drops alpha as it copies, in one pass.
        raw = _RAW_MODES[(colour, int(array.shape[2]))]
        return Image.frombuffer("RGB", size, array, "raw", raw, 0, 1)
    image = frame.crop(crop) if crop is not None else frame
    if colour == "bgr" and image.mode not in ("L", "1", "I", "F"):
        blue, green, red = image.convert("RGB").split()
        image = Image.merge("RGB", (red, green, blue))
    return image


def preprocess(frame: Frame, resolution: int, *, colour: str = "rgb", crop: Optional[Box] = None,
               version: int = PREPROCESSING_VERSION) -> bytes:
    """A camera frame (an ``H x W x 3`` colour or ``H x W`` gray uint8 array, or a PIL image) as
    the model's input: ``resolution**2`` bytes of 8-bit gray, row-major. ``colour`` is the
    channel order of a colour frame (``"rgb"``, or ``"bgr"`` as OpenCV gives it); ``crop`` a
    (left, top, right, bottom) box taken first (``Policy`` gives the camera contract's).

    Pillow's ``L`` conversion is Rec. 601 luma in the fixed point hausr uses
    (``(19595 R + 38470 G + 7471 B + 32768) >> 16``), and its ``BILINEAR`` resize (without
    ``reducing_gap``) is the convolution whose support widens with the downscale that training
    uses; the frame is resized whole, as training resizes its views, which is why ``Policy``
    checks its aspect ratio first.

    ``version`` 3 then brings the frame to mean 128 and standard deviation 32 grey levels, as
    the server does for a checkpoint of that version: what the model sees, for a robot that
    compares frames itself. ``Policy`` sends version 2's frames to every grey checkpoint.

    ``version`` 4 is colour, for a checkpoint behind the pretrained encoder: the RGB frame
    resized whole by the same ``BILINEAR`` convolution, each channel alike, as
    ``resolution**2 * 3`` bytes, row-major with R, G and B interleaved (``frame_raw``'s
    layout for such a checkpoint)."""
    if version not in SERVED_PREPROCESSING:
        raise ValueError(f"preprocessing version {version}: this client makes versions {SERVED_PREPROCESSING}")
    image = _image(frame, colour, crop)
    if version == COLOUR_PREPROCESSING:
        if image.mode != "RGB":
            image = image.convert("RGB")
        if image.size != (resolution, resolution):
            image = image.resize((resolution, resolution), Image.BILINEAR)
        return image.tobytes()
    if image.mode == "RGB":
        image = image.convert("L")
    elif image.mode != "L":
        image = image.convert("RGB").convert("L")
    if image.size != (resolution, resolution):
        image = image.resize((resolution, resolution), Image.BILINEAR)
    gray = image.tobytes()
    return normalise(gray) if version == 3 else gray


def normalise(gray: bytes) -> bytes:
    """Preprocessing version 3's last step, as the server computes it: each value to
    ``128 + (v - mean) * 32 / max(sd, 1)``, rounded half away from zero, clamped to 0..255."""
    values = np.frombuffer(gray, dtype=np.uint8).astype(np.float64)
    mean = values.mean()
    sd = np.sqrt(((values - mean) ** 2).mean())
    scaled = 128.0 + (values - mean) * (32.0 / max(sd, 1.0))
    rounded = np.sign(scaled) * np.floor(np.abs(scaled) + 0.5)
    return np.clip(rounded, 0, 255).astype(np.uint8).tobytes()


def _png(frame: bytes, resolution: int) -> str:
    """A preprocessed frame (gray, or interleaved RGB) as a base64 PNG."""
    mode = "RGB" if len(frame) == 3 * resolution * resolution else "L"
    out = io.BytesIO()
    Image.frombytes(mode, (resolution, resolution), frame).save(out, format="PNG")
    return base64.b64encode(out.getvalue()).decode()


@dataclass
class Step:
    """One answer of the policy."""

    probabilities: List[float]
    action: str
    #: The critic's value; ``None`` for a planner checkpoint, which has no network.
    value: Optional[float]
    arrived: bool
    #: The probability that the robot is at its goal, and the threshold ``arrived`` uses.
    arrival_probability: float
    arrival_threshold: float
    checkpoint: str
    episode: Optional[str]
    raw: Dict[str, Any] = field(repr=False, default_factory=dict)
    #: A planner's belief: ``state``, ``confidence``, ``goal_belief``, ``far``… (``None``
    #: for a network's answer).
    localisation: Optional[Dict[str, Any]] = None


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
    busy server, ``network_retries`` those after a network error or timeout, ``max_backoff``
    (seconds) the wait between two. ``token`` defaults to the ``HAUSR_API_TOKEN`` environment
    variable.

    The camera: ``colour`` is the channel order of colour frames (``"rgb"`` or ``"bgr"``).
    Every frame is checked against the checkpoint's camera contract (the aspect ratio and
    horizontal field of view of the room's views): with ``camera_fov`` (the robot camera's
    horizontal field of view, degrees) a wider camera's frames are centre-cropped to the
    contract's field of view; without it a frame of another aspect ratio raises
    ``CameraMismatch``. ``check_camera=False``, or a checkpoint whose contract gives no view
    size, squashes every frame whole as before.

    An image goal is registered with the room (``POST /scenes/{id}/goals``, fitted to the
    contract as frames are) and raises ``GoalRefused`` if it matches no state; ``goal_match``
    then says which state it matched. ``check_goal=False``, or a model with no one room to
    register in, sends the image to ``/act`` unchecked as before."""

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
        network_retries: int = 4,
        max_backoff: float = 2.0,
        sample: bool = False,
        colour: str = "rgb",
        camera_fov: Optional[float] = None,
        check_camera: bool = True,
        check_goal: bool = True,
        session: Optional[requests.Session] = None,
    ):
        if checkpoint is not None and alias is not None:
            raise ValueError("give checkpoint or alias, not both")
        if checkpoint is None and alias is None and scene is None:
            raise ValueError("name the model: checkpoint=, alias= or scene=")
        if colour not in COLOURS:
            raise ValueError(f"colour is one of {', '.join(COLOURS)}, got {colour!r}")
        self.server = server.rstrip("/")
        self.model = checkpoint if checkpoint is not None else alias
        self.scene = scene
        self.timeout = timeout
        self.sample = sample
        self.colour = colour
        self.camera_fov = camera_fov
        self.check_camera = check_camera
        self.check_goal = check_goal
        # One connection, kept alive across steps.
        self.transport = Transport(
            self.server, token=token, timeout=timeout, retries=retries,
            network_retries=network_retries, max_backoff=max_backoff, session=session,
        )
        self.session = self.transport.session
        self.recovered = 0
        self._latencies: List[float] = []
        self._episode: Optional[str] = None
        self._window: List[bytes] = []
        self._fits: Dict[Tuple[int, int], Union[Box, None, CameraMismatch]] = {}
        self.checkpoint: Optional[str] = None
        self.resolution: Optional[int] = None
        self.preprocessing = PREPROCESSING_VERSION
        self.contract: Optional[Dict[str, Any]] = None
        #: The camera the contract expects of this room (None: the contract does not say).
        self.expected: Optional[Expectation] = None
        #: The room the image goal was registered in, and what it matched.
        self.goal_match: Optional[Goal] = None
        self._rooms: List[str] = []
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

    @property
    def retried(self) -> int:
        """Requests repeated after a busy (503) answer."""
        return self.transport.retried

    @property
    def network_retried(self) -> int:
        """Requests repeated after a network error or timeout."""
        return self.transport.network_retried

    @property
    def max_backoff(self) -> float:
        return self.transport.max_backoff

    # HTTP ------------------------------------------------------------------------------------

    def _request(self, method: str, path: str, body: Optional[Dict[str, Any]] = None,
                 episode_step: bool = False) -> Dict[str, Any]:
        # A step is not resent blindly (the server may have taken its frame already): act
        # starts the episode again from its window instead. Everything else may be resent.
        response = self.transport.request(
            method, path, json=body, network=NEVER if episode_step else ANY, episode_step=episode_step,
        )
        if path == "/act":
            self._latencies.append(self.transport.last_round_trip * 1e3)
        return decode(response, method, path)

    def _describe(self, model: str) -> None:
        detail = self._request("GET", f"/checkpoints/{model}")
        contract = detail.get("camera_contract", {})
        version = contract.get("preprocessing_version", PREPROCESSING_VERSION)
        if version not in SERVED_PREPROCESSING:
            raise IncompatibleServer(
                0,
                f"checkpoint {detail['id']} takes frames of preprocessing version {version}; this client drives versions {SERVED_PREPROCESSING}",
            )
        self.preprocessing = int(version)
        self.checkpoint = detail["id"]
        self.resolution = int(detail["resolution"])
        self.contract = contract
        self._rooms = [str(r.get("scene")) for r in contract.get("rooms") or [] if r.get("scene")]
        if not self._rooms and detail.get("scene"):
            self._rooms = [str(detail["scene"])]
        self.expected = camera.expectation(contract, self.scene) if self.check_camera else None
        self._fits.clear()

    # The camera ------------------------------------------------------------------------------

    def fit(self, frame: Frame) -> Optional[Box]:
        """The crop that fits ``frame`` to the camera contract (``None``: it fits whole), or
        ``CameraMismatch`` saying what differs. One answer per frame size, kept."""
        size = frame_size(frame)
        if self.expected is None:
            return None
        if size not in self._fits:
            if len(self._fits) > 16:
                self._fits.clear()
            try:
                self._fits[size] = camera.fit(size, self.expected, self.camera_fov)
            except CameraMismatch as mismatch:
                self._fits[size] = mismatch
        fitted = self._fits[size]
        if isinstance(fitted, CameraMismatch):
            raise CameraMismatch(fitted.detail)
        return fitted

    def frame(self, frame: Frame) -> bytes:
        """A camera frame as this checkpoint's input: fitted to the contract, preprocessed."""
        assert self.resolution is not None
        # A grey checkpoint of any version takes version 2's frames (the server normalises).
        version = COLOUR_PREPROCESSING if self.preprocessing == COLOUR_PREPROCESSING else PREPROCESSING_VERSION
        return preprocess(frame, self.resolution, colour=self.colour, crop=self.fit(frame), version=version)

    # The episode -----------------------------------------------------------------------------

    def reset(self, goal: Union[Frame, int, str, None] = None) -> None:
        """Ends the episode; the next ``act`` starts a new one (towards ``goal`` if given)."""
        self._episode = None
        self._window = []
        if goal is not None:
            self._goal_source = goal
            self._goal_spec = None

    def _goal_room(self) -> Optional[str]:
        """The room an image goal is registered in: the one named, else the model's only one."""
        if self.scene is not None:
            return self.scene
        return self._rooms[0] if len(self._rooms) == 1 else None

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
                room = self._goal_room()
                if self.check_goal and room is not None:
                    # Checked where it is used: a photo of a place the room does not hold is
                    # refused here rather than steering the robot somewhere.
                    fitted = _image(goal, self.colour, self.fit(goal))
                    self.goal_match = register_goal(self.transport, room, fitted)
                    self._goal_spec = {"goal_id": self.goal_match.id}
                else:
                    # Preprocessed here as frames are, sent once per episode as a small PNG.
                    assert self.resolution is not None
                    self._goal_spec = {"image": _png(self.frame(goal), self.resolution)}
        return self._goal_spec

    def act(self, frame: Frame, taken: Optional[str] = None) -> Step:
        """The policy's answer for the robot's newest camera frame. ``taken`` is the action the
        robot really took since the last answer, when it was not the one answered (a planner's
        belief follows it)."""
        if self.resolution is None:
            # Named by scene only: the first answer names the checkpoint.
            self._bootstrap(frame)
        assert self.resolution is not None
        preprocessed = self.frame(frame)
        self._window = (self._window + [preprocessed])[-STACK:]
        if self._episode is not None:
            body: Dict[str, Any] = {"episode": self._episode, "frame_raw": _b64(preprocessed)}
            if self.sample:
                body["sample"] = True
            if taken is not None:
                body["taken"] = taken
            try:
                return self._answer(self._request("POST", "/act", body, episode_step=True))
            except (EpisodeLost, Unreachable):
                # Another replica, a restart, an idle timeout, or an answer lost on the way:
                # start again from the window, which is the same however often it is sent.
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
        # The scene's newest checkpoint is only known by asking; its resolution and camera
        # contract then by its description. The probe's goal is the scene's first state, so
        # that an image goal is fitted and registered only once the contract is known; its
        # answer is not used: the episode starts after.
        answer = self._request("POST", "/act", {
            "scene": self.scene, "goal": {"state": 0}, "frame": _png_any(frame),
        })
        self._describe(answer["checkpoint"])

    def _answer(self, answer: Dict[str, Any]) -> Step:
        self._episode = answer.get("episode")
        self.checkpoint = answer["checkpoint"]
        arrival = answer.get("arrival", {})
        return Step(
            probabilities=[float(p) for p in answer["probabilities"]],
            action=answer["action"],
            value=None if answer.get("value") is None else float(answer["value"]),
            arrived=bool(answer["arrived"]),
            arrival_probability=float(arrival.get("probability", float("nan"))),
            arrival_threshold=float(arrival.get("threshold", float("nan"))),
            checkpoint=answer["checkpoint"],
            episode=self._episode,
            raw=answer,
            localisation=answer.get("localisation"),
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
        self.transport.close()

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
