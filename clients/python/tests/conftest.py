"""A real ``hausr serve`` for the client's tests, started as tests/schemathesis.sh starts it: on a
free port, in a fresh data dir, its URL read from its first line. One training worker; the
``/act`` queue holds one request, so concurrent robots really meet ``503``.

The room is a generated one (``hausr scene generate --layout random``, twelve cells), trained
for real (the ``quick`` preset, shortened to 30,000 frames of a tiny network: pretrain, then
train) towards one goal, once per session."""

from __future__ import annotations

import json
import os
import subprocess
import time
import zipfile
from collections import deque
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np
import pytest
import requests
from PIL import Image

ROOT = Path(__file__).resolve().parents[3]
ACTIONS = ("move_forward", "move_backward", "turn_left", "turn_right")


def binary() -> Path:
    path = Path(os.environ.get("HAUSR_BIN", ROOT / "target" / "release" / "hausr"))
    if not path.is_file():
        pytest.fail(f"no hausr binary at {path} (build it, or set HAUSR_BIN)")
    return path


class Server:
    def __init__(self, work: Path, *extra: str):
        self.log = work / "server.log"
        self.process = subprocess.Popen(
            [str(binary()), "serve", "--addr", "127.0.0.1:0", "--data-dir", str(work / "data"),
             "--workers", "1", "--static-dir", str(work / "no-static"), "--no-calibrate",
             "--no-demo", *extra],
            stdout=open(self.log, "w"), stderr=subprocess.STDOUT,
        )
        self.url = ""
        for _ in range(600):
            text = self.log.read_text()
            for line in text.splitlines():
                if line.startswith("hausr listening on "):
                    self.url = line.removeprefix("hausr listening on ").strip()
            if self.url or self.process.poll() is not None:
                break
            time.sleep(0.1)
        if not self.url:
            self.stop()
            pytest.fail(f"the server did not start:\n{self.log.read_text()}")
        self.http = requests.Session()

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=60)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()

    def wait_job(self, job: str, timeout: float = 900) -> Dict:
        deadline = time.time() + timeout
        while time.time() < deadline:
            row = self.http.get(f"{self.url}/jobs/{job}").json()
            if row["status"] in ("succeeded", "failed", "cancelled"):
                assert row["status"] == "succeeded", row
                return row
            time.sleep(1)
        pytest.fail(f"job {job} did not finish in {timeout} s")


class Room:
    """A scene file's graph and views: the robot's world (its camera sees the room's views)."""

    def __init__(self, path: Path):
        with zipfile.ZipFile(path) as archive:
            scene = json.loads(archive.read("scene.json"))
            self.views: List[np.ndarray] = [
                np.asarray(Image.open(archive.open(state["view"])).convert("RGB"))
                for state in scene["states"]
            ]
        order = scene.get("actions", list(ACTIONS))
        self.next: List[List[Optional[int]]] = [
            [state["next"][order.index(a)] for a in ACTIONS] for state in scene["states"]
        ]

    def __len__(self) -> int:
        return len(self.views)

    def step(self, state: int, action: str) -> int:
        target = self.next[state][ACTIONS.index(action)]
        return state if target is None else target

    def distances_to(self, goal: int) -> List[Optional[int]]:
        """Shortest action counts from every state to ``goal``."""
        back: List[List[int]] = [[] for _ in self.views]
        for s, targets in enumerate(self.next):
            for t in targets:
                if t is not None:
                    back[t].append(s)
        dist: List[Optional[int]] = [None] * len(self.views)
        dist[goal] = 0
        queue = deque([goal])
        while queue:
            t = queue.popleft()
            for s in back[t]:
                if dist[s] is None:
                    dist[s] = dist[t] + 1
                    queue.append(s)
        return dist


GOAL = 5
TRAIN_FRAMES = 150000


@pytest.fixture(scope="session")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("hausr")


@pytest.fixture(scope="session")
def server(work):
    server = Server(work, "--act-queue", "1")
    yield server
    server.stop()


@pytest.fixture(scope="session")
def trained(server, work):
    """(scene id, checkpoint id, Room) of a generated room trained towards GOAL."""
    path = work / "room.zip"
    subprocess.run(
        [str(binary()), "scene", "generate", "--layout", "random", "--seed", "3", "--cells", "12",
         "--width", "96", "--height", "72", "-o", str(path)],
        check=True, capture_output=True,
    )
    scene = server.http.post(
        f"{server.url}/scenes", data=path.read_bytes(),
        headers={"Content-Type": "application/octet-stream"},
    ).json()["id"]
    # A tiny network trained until it walks to the goal from across the 48-state room, on a
    # budget a random walk rarely meets (test_client.py): 30,000 frames did not.
    net = {"channels": [8, 16, 16], "feature_dim": 32, "fusion_dim": 64, "hidden_dim": 32}
    config = {"preset": "quick", "agents": 8, "net": net}
    pretrain = server.http.post(f"{server.url}/jobs", json={
        "kind": "pretrain", "scene": scene, "goals": [GOAL], "config": {**config, "steps": 30000}}).json()
    pre = server.wait_job(pretrain["id"])["output_checkpoint"]
    train = server.http.post(f"{server.url}/jobs", json={
        "kind": "train", "checkpoint": pre, "scene": scene, "goals": [GOAL],
        "config": {**config, "steps": TRAIN_FRAMES}}).json()
    checkpoint = server.wait_job(train["id"])["output_checkpoint"]
    return scene, checkpoint, Room(path)


@pytest.fixture(scope="session")
def encoder_checkpoint(server, trained) -> str:
    """A checkpoint of the same room behind the pretrained encoder (colour frames at 96 x 96,
    preprocessing version 4), trained briefly: its frames, not its walking, are under test."""
    scene = trained[0]
    net = {"encoder": "efficientnet-lite0", "feature_dim": 32, "fusion_dim": 64, "hidden_dim": 32}
    config = {"preset": "quick", "agents": 8, "net": net, "steps": 2000, "resolution": 96, "preprocessing": 4}
    job = server.http.post(f"{server.url}/jobs", json={
        "kind": "train", "scene": scene, "goals": [GOAL], "config": config}).json()
    assert "id" in job, job
    return server.wait_job(job["id"])["output_checkpoint"]
