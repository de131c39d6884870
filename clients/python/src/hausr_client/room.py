"""The robot owner's whole path before ``/act``, on a machine with Python and no Rust: a capture
folder becomes a scene, goal photos become goals, the scene a trained and evaluated checkpoint
under an alias, and the alias a ``Policy``.

Every call is the server's own HTTP API (openapi.yaml); nothing here builds, matches or trains
on the robot."""

from __future__ import annotations

import io
import os
import tempfile
import time
import uuid
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Callable, Dict, Iterable, List, Optional, Sequence, Tuple, Union

import numpy as np
from PIL import Image

from .errors import CaptureFailed, GoalRefused, HausrError, JobFailed, Unprocessable
from .transport import ANY, IDEMPOTENCY_KEY, Transport, new_key

#: Files stored rather than deflated in the capture's zip: they are compressed already.
STORED_SUFFIXES = {".jpg", ".jpeg", ".png", ".bin", ".gz", ".zip", ".mp4", ".mov", ".heic"}
#: Jobs end in one of these.
ENDED = ("succeeded", "failed", "cancelled")

Photo = Union[str, os.PathLike, bytes, np.ndarray, Image.Image]
JobCallback = Callable[[Dict[str, Any]], None]
UploadCallback = Callable[[int, int], None]


@dataclass
class Scene:
    """A scene built from a capture, with the build's report (the capture job's ``result``)."""

    id: str
    job: str
    report: Dict[str, Any] = field(repr=False, default_factory=dict)

    @property
    def extent_m(self) -> Tuple[float, float]:
        """The walk's extent along the grid's x and z, metres: a wrong scale shows here."""
        x, z = self.report.get("extent", [float("nan"), float("nan")])
        return float(x), float(z)

    @property
    def states(self) -> int:
        return int(self.report.get("states", 0))

    @property
    def dropped_cells(self) -> List[Dict[str, Any]]:
        """Cells with frames for some headings but not all four, and the headings missing."""
        return list(self.report.get("dropped_cells", []))

    @property
    def unused_frames(self) -> List[Dict[str, Any]]:
        """Every frame the build matched to no state, with its reason."""
        return list(self.report.get("unused", []))


@dataclass
class Goal:
    """A goal registered in a scene: a state, and for a photo how close its match was."""

    id: str
    scene: str
    state: int
    #: Mean absolute difference (0–255) of the photo and the matched view; None for a state.
    distance: Optional[float]
    #: The nearest other state and its distance, when registered from a photo.
    runner_up: Optional[Dict[str, Any]]
    pose: Dict[str, Any] = field(default_factory=dict)
    raw: Dict[str, Any] = field(repr=False, default_factory=dict)


@dataclass
class Training:
    """A finished training job and the checkpoint it wrote."""

    job: str
    checkpoint: str
    #: What the server expected when it queued the job, and what it took (seconds).
    expected_seconds: Optional[float]
    seconds: float
    raw: Dict[str, Any] = field(repr=False, default_factory=dict)


@dataclass
class GoalResult:
    """One goal's evaluation beside the random walk from the same starts."""

    goal: int
    trained: bool
    episodes: int
    success_rate: float
    spl: float
    random_success_rate: Optional[float]
    random_spl: Optional[float]


@dataclass
class Evaluation:
    """An evaluate job's per-goal table."""

    checkpoint: str
    job: str
    goals: List[GoalResult]
    report: Dict[str, Any] = field(repr=False, default_factory=dict)


def zip_capture(folder: Union[str, os.PathLike], out: IO[bytes]) -> int:
    """Writes the capture folder as a zip into ``out`` (paths relative to the folder, so the
    capture's index file is at the archive's root) and returns how many files it holds."""
    root = Path(folder)
    if not root.is_dir():
        raise FileNotFoundError(f"no capture folder at {root}")
    count = 0
    with zipfile.ZipFile(out, "w", allowZip64=True) as archive:
        for path in sorted(root.rglob("*")):
            # Links are refused by the server's archive check; what they point at is sent.
            if not path.is_file():
                continue
            compress = zipfile.ZIP_STORED if path.suffix.lower() in STORED_SUFFIXES else zipfile.ZIP_DEFLATED
            archive.write(path, path.relative_to(root).as_posix(), compress_type=compress)
            count += 1
    if count == 0:
        raise FileNotFoundError(f"the capture folder {root} holds no files")
    return count


class _ProgressReader(io.RawIOBase):
    """A file read from the start, telling ``on_read`` how many bytes have gone, so an upload
    can show its progress; ``len()`` lets ``requests`` send a Content-Length."""

    def __init__(self, source: IO[bytes], size: int, on_read: Optional[UploadCallback]):
        super().__init__()
        self.source = source
        self.size = size
        self.sent = 0
        self.on_read = on_read
        source.seek(0)

    def __len__(self) -> int:
        return self.size

    def readable(self) -> bool:
        return True

    def read(self, n: int = -1) -> bytes:
        chunk = self.source.read(n if n is not None and n >= 0 else -1)
        self.sent += len(chunk)
        if self.on_read is not None and chunk:
            self.on_read(self.sent, self.size)
        return chunk

    def close(self) -> None:
        # The archive is the caller's to close: a retry reads it again.
        super().close()


def photo_body(photo: Photo) -> Tuple[bytes, str]:
    """A goal photo as the body and content type ``POST /scenes/{id}/goals`` takes."""
    if isinstance(photo, (str, os.PathLike)):
        path = Path(photo)
        suffix = path.suffix.lower()
        kind = {".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".png": "image/png"}.get(suffix, "application/octet-stream")
        return path.read_bytes(), kind
    if isinstance(photo, bytes):
        return photo, "application/octet-stream"
    image = Image.fromarray(np.ascontiguousarray(photo)) if isinstance(photo, np.ndarray) else photo
    out = io.BytesIO()
    image.save(out, format="PNG")
    return out.getvalue(), "image/png"


def turn_body(photos: Sequence[Photo]) -> Tuple[bytes, str]:
    """A goal's turn of photos (each taken after a right turn in place) as the multipart body
    ``POST /scenes/{id}/goals`` takes: one file part a photo, in order."""
    boundary = "hausr-client-" + uuid.uuid4().hex
    out = io.BytesIO()
    for i, photo in enumerate(photos):
        data, kind = photo_body(photo)
        out.write(
            f'--{boundary}\r\nContent-Disposition: form-data; name="file"; filename="turn-{i}"\r\n'
            f"Content-Type: {kind}\r\n\r\n".encode()
        )
        out.write(data)
        out.write(b"\r\n")
    out.write(f"--{boundary}--\r\n".encode())
    return out.getvalue(), f"multipart/form-data; boundary={boundary}"


def register_goal(http: Transport, scene: str, photo: Union[Photo, Sequence[Photo]]) -> Goal:
    """Registers a goal photo in ``scene``: the server matches it to the nearest view. A list of
    up to four photos is a turn: the goal, then the view after each right turn in place, which
    tells apart places whose one view looks alike. A photo that matches no state closely
    enough, or two states alike, raises ``GoalRefused`` with the server's detail (the nearest
    state and its distance). Registering the same state again answers the existing goal, so
    this call may be retried."""
    if isinstance(photo, (list, tuple)):
        body, kind = turn_body(photo) if len(photo) > 1 else photo_body(photo[0])
    else:
        body, kind = photo_body(photo)
    try:
        answer = http.json("POST", f"/scenes/{scene}/goals", body=body, headers={"Content-Type": kind}, network=ANY)
    except Unprocessable as refused:
        raise GoalRefused(refused.status, refused.detail, refused.problem) from None
    return _goal(answer)


def _goal(answer: Dict[str, Any]) -> Goal:
    return Goal(
        id=answer["id"],
        scene=answer["scene"],
        state=int(answer["state"]),
        distance=answer.get("match_distance"),
        runner_up=answer.get("runner_up"),
        pose=answer.get("pose") or {},
        raw=answer,
    )


def _goal_key(goal: Union[Goal, str, int]) -> Union[str, int]:
    return goal.id if isinstance(goal, Goal) else goal


class StillRunning(HausrError):
    """A job had not ended when the caller's time was up."""

    def __init__(self, detail: str, job: Dict[str, Any]):
        super().__init__(0, detail)
        self.job = job


class Client:
    """A hausr server's scenes, goals, jobs and aliases, for the robot's owner.

    ``token`` defaults to ``HAUSR_API_TOKEN``. Reads, goal registrations, alias changes and
    capture uploads are retried after network errors (``network_retries`` times, backing off
    up to ``max_backoff`` seconds); queuing a job is retried only when the request never left
    this machine, so a job is never queued twice."""

    def __init__(
        self,
        server: str,
        *,
        token: Optional[str] = None,
        timeout: float = 30.0,
        network_retries: int = 4,
        max_backoff: float = 2.0,
        poll: float = 2.0,
    ):
        self.server = server.rstrip("/")
        self.token = token
        self.poll = poll
        self.http = Transport(
            self.server, token=token, timeout=timeout, network_retries=network_retries, max_backoff=max_backoff
        )

    # Reading ---------------------------------------------------------------------------------

    def health(self) -> Dict[str, Any]:
        return self.http.json("GET", "/healthz")

    def job(self, job: str, wait: float = 0) -> Dict[str, Any]:
        """A job as it is now, or once it ends if that is within ``wait`` seconds (at most 60)."""
        seconds = max(0, min(60, int(wait)))
        return self.http.json("GET", f"/jobs/{job}", params={"wait": seconds}, timeout=self.http.timeout + seconds)

    def wait(self, job: str, *, on_progress: Optional[JobCallback] = None,
             timeout: Optional[float] = None) -> Dict[str, Any]:
        """Waits for a job to succeed, telling ``on_progress`` its state every ``poll`` seconds;
        a failed or cancelled job raises ``JobFailed`` with its error."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            row = self.job(job, wait=self.poll)
            if on_progress is not None:
                on_progress(row)
            status = row.get("status")
            if status == "succeeded":
                return row
            if status in ENDED:
                reason = row.get("error") or f"the job was {status}"
                raise JobFailed(f"{row.get('kind', 'job')} job {job} {status}: {reason}", row)
            if deadline is not None and time.monotonic() > deadline:
                raise StillRunning(f"job {job} is still {status} after {timeout:g} s", row)

    # The path --------------------------------------------------------------------------------

    def upload_capture(
        self,
        folder: Union[str, os.PathLike],
        *,
        name: Optional[str] = None,
        options: Optional[Dict[str, Any]] = None,
        on_upload: Optional[UploadCallback] = None,
        on_progress: Optional[JobCallback] = None,
        timeout: Optional[float] = None,
    ) -> Scene:
        """Zips a capture folder (nerfstudio, COLMAP or an odometry log), uploads it and waits
        for the scene its capture job builds. ``options`` are the build options of
        ``POST /scenes`` (``grid``, ``camera_height``, ``capture_fov``, ``meters_per_unit``, …);
        ``name`` defaults to the folder's name. A build that fails raises ``CaptureFailed``
        with its reason."""
        folder = Path(folder)
        params: Dict[str, Any] = {k: _query_value(v) for k, v in (options or {}).items()}
        params["name"] = name or folder.resolve().name
        with tempfile.TemporaryFile(prefix="hausr-capture-") as archive:
            zip_capture(folder, archive)
            size = archive.seek(0, io.SEEK_END)
            job = self._send_capture(archive, size, params, on_upload)
        try:
            row = self.wait(job["id"], on_progress=on_progress, timeout=timeout)
        except JobFailed as failed:
            raise CaptureFailed(failed.job.get("error") or failed.detail, failed.job) from None
        return Scene(id=row["output_scene"], job=row["id"], report=row.get("result") or {})

    def _send_capture(self, archive: IO[bytes], size: int, params: Dict[str, Any],
                      on_upload: Optional[UploadCallback]) -> Dict[str, Any]:
        # One key for every try: an upload that reached the server but lost its answer is
        # answered again with its job instead of being built twice.
        return self.http.json(
            "POST", "/scenes",
            body=lambda: _ProgressReader(archive, size, on_upload),
            headers={"Content-Type": "application/zip", IDEMPOTENCY_KEY: new_key()},
            params=params,
            timeout=max(self.http.timeout, 120.0),
            network=ANY,
            busy=False,
        )

    def register_goal(self, scene: str, photo: Union[Photo, Sequence[Photo]]) -> Goal:
        """Registers a goal photo (a path, JPEG/PNG bytes, an array or a PIL image) in a scene,
        or a list of up to four taken as a turn (each after a right turn in place), raising
        ``GoalRefused`` (with the nearest state and its distance) when it matches no state;
        ``register_goal(scene, 26)`` would be a state: use ``goal_state`` for that."""
        return register_goal(self.http, scene, photo)

    def goal_state(self, scene: str, state: int) -> Goal:
        """Registers a state of the scene as a goal."""
        return _goal(self.http.json("POST", f"/scenes/{scene}/goals", json={"state": int(state)}, network=ANY))

    def submit(self, request: Dict[str, Any]) -> Dict[str, Any]:
        """Queues a job (``POST /jobs``). It is sent with an ``Idempotency-Key``, so a retry after
        a network error gets the job the first try queued, never a second one."""
        return self.http.json("POST", "/jobs", json=request, headers={IDEMPOTENCY_KEY: new_key()},
                              network=ANY, busy=False)

    def train(
        self,
        scene: str,
        goals: Optional[Iterable[Union[Goal, str, int]]] = None,
        *,
        preset: Optional[str] = None,
        config: Optional[Dict[str, Any]] = None,
        checkpoint: Optional[str] = None,
        on_progress: Optional[JobCallback] = None,
        timeout: Optional[float] = None,
        method: str = "hausr",
    ) -> Training:
        """Trains a policy in the scene towards ``goals`` (default: the scene's registered
        goals) with no settings but ``preset`` (default: the server's) and ``config``'s
        overrides, and waits for its checkpoint. ``on_progress`` sees the job as it runs:
        ``progress``, ``step``/``total_steps``, ``frames_per_second``, ``expected_seconds``.
        ``method`` is ``hausr``, ``baseline`` (λ = 0) or ``planner`` (no network: its job
        maps the scene and finishes in seconds)."""
        kinds = {"hausr": "train", "baseline": "baseline", "planner": "planner"}
        if method not in kinds:
            raise ValueError(f"method {method!r}: expected one of {', '.join(kinds)}")
        request: Dict[str, Any] = {"kind": kinds[method], "scene": scene}
        if goals is not None:
            request["goals"] = [_goal_key(g) for g in goals]
        if checkpoint is not None:
            request["checkpoint"] = checkpoint
        settings = dict(config or {})
        if preset is not None:
            settings["preset"] = preset
        if settings:
            request["config"] = settings
        started = time.monotonic()
        job = self.submit(request)
        if on_progress is not None:
            on_progress(job)
        row = self.wait(job["id"], on_progress=on_progress, timeout=timeout)
        return Training(
            job=row["id"],
            checkpoint=row["output_checkpoint"],
            expected_seconds=job.get("expected_seconds"),
            seconds=time.monotonic() - started,
            raw=row,
        )

    def evaluate(
        self,
        checkpoint: str,
        *,
        goals: Optional[Iterable[Union[Goal, str, int]]] = None,
        scene: Optional[str] = None,
        config: Optional[Dict[str, Any]] = None,
        on_progress: Optional[JobCallback] = None,
        timeout: Optional[float] = None,
    ) -> Evaluation:
        """Evaluates a checkpoint (an evaluate job: default its own goals in its own room) and
        returns the per-goal success and SPL beside the random walk's from the same starts."""
        request: Dict[str, Any] = {"kind": "evaluate", "checkpoint": checkpoint}
        if goals is not None:
            request["goals"] = [_goal_key(g) for g in goals]
        if scene is not None:
            request["scene"] = scene
        if config:
            request["config"] = dict(config)
        job = self.submit(request)
        row = self.wait(job["id"], on_progress=on_progress, timeout=timeout)
        listed = self.http.json("GET", f"/checkpoints/{checkpoint}/evaluations").get("evaluations", [])
        mine = [e for e in listed if e.get("job") == row["id"]]
        if not mine:
            raise JobFailed(f"evaluate job {row['id']} succeeded but checkpoint {checkpoint} lists no evaluation of it", row)
        report = mine[0].get("report") or {}
        return Evaluation(checkpoint=checkpoint, job=row["id"], goals=_goal_results(report), report=report)

    def set_alias(self, name: str, checkpoint: str) -> Dict[str, Any]:
        """Points an alias at a checkpoint (creating or moving it)."""
        return self.http.json("PUT", f"/aliases/{name}", json={"checkpoint": checkpoint}, network=ANY)

    def policy(self, alias: str, **kwargs: Any) -> "Policy":  # noqa: F821 - imported below
        """A ``Policy`` for an alias (or checkpoint id); ``kwargs`` go to ``Policy``."""
        from . import Policy

        kwargs.setdefault("token", self.token)
        return Policy(self.server, alias=alias, **kwargs)

    def close(self) -> None:
        self.http.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *_: object) -> None:
        self.close()


def _query_value(value: Any) -> str:
    if isinstance(value, (list, tuple)):
        return ",".join(str(v) for v in value)
    return str(value)


def _goal_results(report: Dict[str, Any]) -> List[GoalResult]:
    random = {row.get("goal"): row for row in report.get("random") or []}
    results = []
    for row in report.get("goals") or []:
        walk = random.get(row.get("goal"))
        results.append(GoalResult(
            goal=int(row["goal"]),
            trained=bool(row.get("trained", True)),
            episodes=int(row.get("episodes", 0)),
            success_rate=float(row.get("success_rate", float("nan"))),
            spl=float(row.get("spl", float("nan"))),
            random_success_rate=None if walk is None else float(walk.get("success_rate", float("nan"))),
            random_spl=None if walk is None else float(walk.get("spl", float("nan"))),
        ))
    return results
