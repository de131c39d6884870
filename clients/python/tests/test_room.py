"""``hausr-client room`` end to end against a real ``hausr serve`` (conftest.py), on a capture
that the server binary's ``scene walk`` renders, at CI size: a tiny room at 96 x 72, a tiny
network trained for a few thousand frames (the path is under test here, not learning; the
conftest's ``trained`` room is where the policy must walk). Then the alias's ``Policy``: the
camera contract applied, image goals registered, and a step whose answer is lost."""

from __future__ import annotations

import io
import json
import math
import os
import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import hausr_client
from hausr_client import CameraMismatch, Client, GoalRefused, preprocess

from conftest import binary

ROOT = Path(__file__).resolve().parents[1]
TINY_NET = {"channels": [8, 16, 16], "feature_dim": 32, "fusion_dim": 64, "hidden_dim": 32}
# A few thousand frames of a tiny network: enough for a checkpoint, its evaluation and /act.
TRAINING = {"preset": "quick", "steps": 3000, "agents": 8, "net": TINY_NET}


def goal_frames(walk: dict, count: int):
    """Frames of the walk's turns in place that face a grid heading most squarely, one a cell:
    the photos a person would take of a spot the capture covered."""
    best = {}
    for index, frame in enumerate(walk["truth"]):
        if frame["kind"] != "turn" or frame["gain"] or frame["blur"]:
            continue
        yaw = frame["rendered"]["yaw_degrees"] % 360
        off = abs((yaw - round(yaw / 90) * 90 + 180) % 360 - 180)
        cell = tuple(frame["cell"])
        if cell not in best or off < best[cell][0]:
            best[cell] = (off, index)
    return [index for _, index in sorted(best.values())[:count]]


def run_room(*args: str) -> subprocess.CompletedProcess:
    """The command as a user runs it (``python -m hausr_client`` is the console script's
    ``main``, which the venv's ``hausr-client`` may predate in a worktree)."""
    return subprocess.run(
        [sys.executable, "-m", "hausr_client", "room", *args],
        capture_output=True, text=True, timeout=600, env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


@pytest.fixture(scope="module")
def room(server, tmp_path_factory):
    """One run of ``hausr-client room`` over a fresh walk capture, with two goal photos that
    match and one that matches nothing."""
    work = tmp_path_factory.mktemp("room")
    walk_dir = work / "walk"
    subprocess.run(
        [str(binary()), "scene", "walk", "--layout", "tiny", "--seed", "1", "--width", "96",
         "--height", "72", "--format", "nerfstudio", "-o", str(walk_dir)],
        check=True, capture_output=True,
    )
    walk = json.loads((walk_dir / "walk.json").read_text())
    transforms = json.loads((walk_dir / "nerfstudio" / "transforms.json").read_text())
    photos = []
    for n, index in enumerate(goal_frames(walk, 2)):
        source = walk_dir / "nerfstudio" / transforms["frames"][index]["file_path"]
        photo = work / f"goal-{n}.jpg"
        Image.open(source).convert("RGB").save(photo, quality=92)
        photos.append(photo)
    nowhere = work / "nowhere.jpg"
    Image.fromarray(np.random.default_rng(0).integers(0, 256, (72, 96, 3), dtype=np.uint8)).save(nowhere, quality=92)
    out = work / "room.json"
    started = time.monotonic()
    result = run_room(
        "--server", server.url, "--capture", str(walk_dir / "nerfstudio"),
        "--goal", str(photos[0]), "--goal", str(nowhere), "--goal", str(photos[1]),
        "--alias", "ci-room", "--json", str(out),
        "--capture-option", "width=96", "--capture-option", "height=72",
        "--config", json.dumps(TRAINING), "--episodes", "5", "--skip-refused",
    )
    seconds = time.monotonic() - started
    print(f"hausr-client room took {seconds:.1f} s\n{result.stdout}\n{result.stderr}")
    assert result.returncode == 0, f"{result.stdout}\n{result.stderr}"
    return {
        "out": json.loads(out.read_text()), "stdout": result.stdout, "stderr": result.stderr,
        "photos": photos, "nowhere": nowhere, "work": work,
    }


def test_the_console_script_is_the_cli():
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert project["project"]["scripts"]["hausr-client"] == "hausr_client.cli:main"
    import hausr_client.cli

    assert callable(hausr_client.cli.main)


def test_the_readme_uses_the_client_as_it_is():
    """The README's Python compiles, and every call it makes on the client, a result or the
    package exists (it cannot run here: it trains with no settings, for many minutes)."""
    import ast

    readme = (ROOT / "README.md").read_text()
    code = re.search(r"```python\n(.*?)```", readme, re.S).group(1)
    tree = ast.parse(code)
    names = {node.attr for node in ast.walk(tree) if isinstance(node, ast.Attribute)
             and isinstance(node.value, ast.Name) and node.value.id == "client"}
    assert names and all(hasattr(Client, name) for name in names), names
    imported = {alias.name for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) for alias in node.names}
    assert all(hasattr(hausr_client, name) for name in imported), imported
    for kind, attributes in ((hausr_client.Scene, ("id", "extent_m", "states", "dropped_cells", "unused_frames")),
                             (hausr_client.Training, ("checkpoint",)),
                             (hausr_client.Evaluation, ("goals",)),
                             (hausr_client.GoalResult, ("goal", "success_rate", "spl", "random_success_rate", "random_spl"))):
        fields = set(getattr(kind, "__dataclass_fields__", {})) | set(dir(kind))
        assert all(a in fields for a in attributes), (kind, attributes)
    assert "hausr-client room --server URL --capture DIR --goal a.jpg --goal b.jpg --alias NAME" in readme


def test_room_runs_the_whole_path(server, room):
    out, stdout = room["out"], room["stdout"]
    # What the build found, in metres and counts.
    assert "extent" in stdout and " m " in stdout, stdout
    report = out["report"]
    assert report["states"] > 0 and len(report["extent_m"]) == 2 and all(x > 0 for x in report["extent_m"])
    assert f"{report['states']} states" in stdout
    assert "dropped cells" in stdout and "unmatched" in stdout
    assert report["unmatched_frames"] == sum(report["unmatched_by_reason"].values())
    # The photo of nowhere was refused with the server's nearest state and distance.
    assert [r["photo"] for r in out["refused_goals"]] == [str(room["nowhere"])]
    assert "mean difference" in out["refused_goals"][0]["detail"]
    assert f"goal {room['nowhere']}: refused" in stdout
    # The two photos are goals of the scene, trained, evaluated and aliased.
    goals = out["goals"]
    assert [g["photo"] for g in goals] == [str(p) for p in room["photos"]]
    registered = server.http.get(f"{server.url}/scenes/{out['scene']}/goals").json()["goals"]
    assert {g["id"] for g in goals} <= {g["id"] for g in registered}
    checkpoint = server.http.get(f"{server.url}/checkpoints/{out['checkpoint']}").json()
    assert sorted(checkpoint["goals"]) == sorted(g["state"] for g in goals)
    rows = out["evaluation"]["goals"]
    assert sorted(r["goal"] for r in rows) == sorted(g["state"] for g in goals)
    for row in rows:
        assert 0 <= row["success_rate"] <= 1 and 0 <= row["spl"] <= 1
        assert row["random_spl"] is not None and row["goal_id"] in {g["id"] for g in goals}
    assert "random walk" in stdout and "SPL" in stdout
    alias = server.http.get(f"{server.url}/aliases/ci-room").json()
    assert alias["checkpoint"] == out["checkpoint"] and out["alias"] == "ci-room"
    # The progress went to stderr: the upload's and the training's.
    assert "uploading" in room["stderr"] and "100%" in room["stderr"] and "training" in room["stderr"]


def test_room_stops_before_training_when_a_goal_matches_nothing(server, room):
    """Without --skip-refused a refused photo ends the command before any training, with the
    scene kept for a rerun."""
    scene = room["out"]["scene"]
    before = server.http.get(f"{server.url}/jobs", params={"kind": "train"}).json()["jobs"]
    out = room["work"] / "refused.json"
    result = run_room(
        "--server", server.url, "--scene", scene, "--goal", str(room["photos"][0]),
        "--goal", str(room["nowhere"]), "--alias", "never-set", "--json", str(out),
    )
    assert result.returncode == 1, result.stdout + result.stderr
    assert "match no state" in result.stderr and f"--scene {scene}" in result.stderr
    written = json.loads(out.read_text())
    assert written["scene"] == scene and "checkpoint" not in written
    assert [r["photo"] for r in written["refused_goals"]] == [str(room["nowhere"])]
    after = server.http.get(f"{server.url}/jobs", params={"kind": "train"}).json()["jobs"]
    assert len(after) == len(before)
    assert server.http.get(f"{server.url}/aliases/never-set").status_code == 404


def test_room_fails_with_the_builds_reason(server, tmp_path):
    """An odometry log without its camera's intrinsics cannot be built: the command ends with
    the server's reason (today the capture job's error; a server that checks it before the 202
    answers it at once), and no scene."""
    walk_dir = tmp_path / "walk"
    subprocess.run(
        [str(binary()), "scene", "walk", "--layout", "tiny", "--seed", "2", "--width", "48",
         "--height", "36", "--format", "odometry", "-o", str(walk_dir)],
        check=True, capture_output=True,
    )
    (walk_dir / "odometry" / "camera.json").unlink()
    out = tmp_path / "failed.json"
    result = run_room("--server", server.url, "--capture", str(walk_dir / "odometry"),
                      "--goal", str(tmp_path / "unused.jpg"), "--alias", "never-built", "--json", str(out))
    assert result.returncode == 1, result.stdout + result.stderr
    assert re.search(r"error: .*capture[-_]fov", result.stderr), result.stderr
    assert "scene" not in json.loads(out.read_text())


def view(server, scene, state):
    png = server.http.get(f"{server.url}/scenes/{scene}/states/{state}/view").content
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


def test_the_camera_contract_is_applied(server, room):
    out = room["out"]
    scene, goal = out["scene"], out["goals"][0]
    client = Client(server.url)
    at_goal = view(server, scene, goal["state"])
    height, width = at_goal.shape[:2]
    policy = client.policy("ci-room", scene=scene, goal=goal["id"])
    assert (policy.expected.width, policy.expected.height) == (width, height)
    direct = policy.act(at_goal).raw["arrival"]["distance"]
    assert direct <= 1.0

    # A square frame would be squashed: refused, saying both shapes.
    square = at_goal[:, :height]
    with pytest.raises(CameraMismatch) as refused:
        policy.act(square)
    assert f"{height}×{height}" in refused.value.detail and f"{width}×{height}" in refused.value.detail
    assert "camera_fov" in refused.value.detail

    # A camera twice as wide (in tan of its half-angle) sees the view at its centre: told its
    # field of view, the client crops the view back out of it.
    canvas = np.zeros((2 * height, 2 * width, 3), np.uint8)
    canvas[height // 2: height // 2 + height, width // 2: width // 2 + width] = at_goal
    wide = math.degrees(2 * math.atan(2 * math.tan(math.radians(policy.expected.fov_degrees) / 2)))
    cropping = client.policy("ci-room", scene=scene, goal=goal["id"], camera_fov=wide)
    assert cropping.fit(canvas) == (width // 2, height // 2, width // 2 + width, height // 2 + height)
    assert cropping.frame(canvas) == policy.frame(at_goal)
    assert cropping.act(canvas).raw["arrival"]["distance"] == pytest.approx(direct, abs=1e-6)
    # Without its field of view the wider frame is refused; a narrower camera cannot be cropped.
    with pytest.raises(CameraMismatch):
        client.policy("ci-room", scene=scene, goal=goal["id"]).act(canvas[:, : 2 * height])
    with pytest.raises(CameraMismatch) as narrow:
        client.policy("ci-room", scene=scene, goal=goal["id"], camera_fov=40).act(at_goal)
    assert "40.0°" in narrow.value.detail

    # The colour order is the caller's: a BGR frame said so is the same frame.
    bgr = client.policy("ci-room", scene=scene, goal=goal["id"], colour="bgr")
    assert bgr.frame(np.ascontiguousarray(at_goal[:, :, ::-1])) == policy.frame(at_goal)
    with pytest.raises(ValueError):
        client.policy("ci-room", scene=scene, goal=goal["id"], colour="rbg")
    # The old behaviour on request: the square frame squashed whole.
    old = client.policy("ci-room", scene=scene, goal=goal["id"], check_camera=False)
    assert old.frame(square) == preprocess(square, old.resolution)
    assert old.act(square).checkpoint == out["checkpoint"]


def test_an_image_goal_is_registered_once_and_refused_when_it_matches_nothing(server, room):
    out = room["out"]
    scene = out["scene"]
    client = Client(server.url)
    photo = Image.open(room["photos"][0])
    policy = client.policy("ci-room", scene=scene, goal=photo)
    step = policy.act(view(server, scene, out["goals"][0]["state"]))
    # Sent as the registered goal's id, matched to the state the command registered.
    assert policy.goal_match.state == out["goals"][0]["state"]
    assert policy._goal_spec == {"goal_id": policy.goal_match.id}
    assert step.episode is not None
    nowhere = client.policy("ci-room", scene=scene, goal=Image.open(room["nowhere"]))
    with pytest.raises(GoalRefused) as refused:
        nowhere.act(view(server, scene, 0))
    assert "mean difference" in refused.value.detail
    assert nowhere.episode is None and nowhere.latency()["count"] == 0


def test_a_goal_is_registered_from_a_turn_of_photos(server, room):
    """Four photos, each after a right turn in place, are sent as one multipart turn and name
    the state of the first."""
    scene = room["out"]["scene"]
    poses = server.http.get(f"{server.url}/scenes/{scene}").json()["poses"]
    at = {(round(p["x"], 3), round(p["z"], 3), int(p["heading"]) % 360): s for s, p in enumerate(poses)}

    def turned(state):
        p = poses[state]
        return at.get((round(p["x"], 3), round(p["z"], 3), (int(p["heading"]) + 90) % 360))

    # A state whose cell keeps all four headings.
    start = next(s for s in range(len(poses)) if turned(s) is not None and turned(turned(s)) is not None
                 and turned(turned(turned(s))) is not None)
    turn = [start]
    for _ in range(3):
        turn.append(turned(turn[-1]))
    goal = Client(server.url).register_goal(scene, [view(server, scene, s) for s in turn])
    assert goal.state == start, goal.raw
    assert goal.raw["photos"] == 4


class LosingRelay:
    """A TCP relay to the server that can lose one answer: the request reaches the server and
    is served, its answer never reaches the client, as when a robot's Wi-Fi drops mid-call.
    ``lose(b"POST /act")`` loses the answer to the next request that starts so."""

    METHODS = (b"GET ", b"POST ", b"PUT ", b"DELETE ")

    def __init__(self, url: str):
        host, port = url.removeprefix("http://").split(":")
        self.target = (host, int(port))
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.url = f"http://127.0.0.1:{self.listener.getsockname()[1]}"
        self.armed = None
        self.lost = 0
        self.lock = threading.Lock()
        threading.Thread(target=self._accept, daemon=True).start()

    def lose(self, request_start: bytes) -> None:
        self.armed = request_start

    def _accept(self) -> None:
        while True:
            try:
                client, _ = self.listener.accept()
            except OSError:
                return
            upstream = socket.create_connection(self.target)
            # The start of the request the connection carries now (requests on one kept-alive
            # connection are sequential, so its answer is the next one back).
            current = {"request": b""}
            threading.Thread(target=self._pump, args=(client, upstream, current, False), daemon=True).start()
            threading.Thread(target=self._pump, args=(upstream, client, current, True), daemon=True).start()

    def _pump(self, source, sink, current, answers: bool) -> None:
        try:
            while True:
                data = source.recv(65536)
                if not data:
                    break
                if not answers and data.startswith(self.METHODS):
                    current["request"] = data[:64]
                if answers:
                    with self.lock:
                        losing = self.armed is not None and current["request"].startswith(self.armed)
                        if losing:
                            self.armed = None
                            self.lost += 1
                    if losing:
                        break
                sink.sendall(data)
        except OSError:
            pass
        for s in (source, sink):
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            s.close()

    def close(self) -> None:
        self.listener.close()


def test_a_step_whose_answer_is_lost_is_not_resent_but_recovered_from_the_window(server, room):
    out = room["out"]
    scene = out["scene"]
    frames = [view(server, scene, s) for s in (0, 1, 2)]
    relay = LosingRelay(server.url)
    try:
        policy = hausr_client.Policy(relay.url, alias="ci-room", scene=scene, goal=out["goals"][0]["id"])
        first = policy.act(frames[0]).episode
        assert policy.act(frames[1]).episode == first
        relay.lose(b"POST /act")
        step = policy.act(frames[2])
        assert relay.lost == 1
        # The step was not sent again: a new episode began from the window the client keeps.
        assert policy.recovered == 1 and policy.network_retried == 0
        assert step.episode not in (None, first)
        r = policy.resolution
        window = [preprocess(f, r) for f in (frames[0], frames[0], frames[1], frames[2])]
        import base64

        direct = server.http.post(f"{server.url}/act", json={
            "checkpoint": out["checkpoint"], "scene": scene, "goal": {"goal_id": out["goals"][0]["id"]},
            "frames_raw": base64.b64encode(b"".join(window)).decode()}).json()
        assert np.allclose(direct["probabilities"], step.probabilities, atol=1e-6)
    finally:
        relay.close()


def test_an_upload_whose_answer_is_lost_is_not_built_twice(server, room):
    """The capture reached the server and queued its job, but the 202 was lost: the client sends
    it again with its idempotency key, and the server answers with that job instead of building
    the capture twice."""
    relay = LosingRelay(server.url)
    try:
        client = Client(relay.url, max_backoff=0.05)
        relay.lose(b"POST /scenes")
        scene = client.upload_capture(room["work"] / "walk" / "nerfstudio", name="lost-answer",
                                      options={"width": 48, "height": 36})
        assert relay.lost == 1
    finally:
        relay.close()
    jobs = server.http.get(f"{server.url}/jobs", params={"kind": "capture"}).json()["jobs"]
    named = [j for j in jobs if (j.get("config") or {}).get("name") == "lost-answer"]
    assert [j["id"] for j in named] == [scene.job]
    assert scene.states > 0


def test_a_job_whose_answer_is_lost_is_queued_once(server, room):
    """The job was queued, but the 202 was lost: the client sends the request again with its
    idempotency key and the server answers with the job it queued."""
    scene = room["out"]["scene"]
    listed = {"kind": "planner", "scene": scene}
    before = {j["id"] for j in server.http.get(f"{server.url}/jobs", params=listed).json()["jobs"]}
    relay = LosingRelay(server.url)
    try:
        client = Client(relay.url, max_backoff=0.05)
        relay.lose(b"POST /jobs")
        job = client.submit({"kind": "planner", "scene": scene, "goals": [0]})
        assert relay.lost == 1 and client.http.network_retried == 1
    finally:
        relay.close()
    after = {j["id"] for j in server.http.get(f"{server.url}/jobs", params=listed).json()["jobs"]}
    assert after - before == {job["id"]}
    server.wait_job(job["id"])
