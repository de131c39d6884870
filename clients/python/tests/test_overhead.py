"""The client's overhead benchmark (hausr_client.overhead, ``hausr-client overhead``) against a
real server: what it measures and prints, never how fast this machine is."""

from __future__ import annotations

import json

import numpy as np
from PIL import Image

from hausr_client import Policy
from hausr_client.cli import main
from hausr_client.overhead import measure

from conftest import GOAL


def camera_frame(view: np.ndarray) -> np.ndarray:
    """A room's view at a phone camera's 640 x 480, as a robot would send it."""
    return np.asarray(Image.fromarray(view).resize((640, 480), Image.BILINEAR))


def test_each_step_is_measured_as_act_and_as_bare_bytes(server, trained):
    scene, checkpoint, room = trained
    policy = Policy(server.url, checkpoint=checkpoint, scene=scene, goal=GOAL)
    result = measure(policy, camera_frame(room.views[0]), steps=12)
    assert len(result.act) == len(result.bare) == len(result.preprocess) == 12
    for act, round_trip, in_call in zip(result.act, result.round_trip_in_act, result.in_call):
        # The round trip is part of the call, so what is left of the call is at least zero.
        assert 0 < round_trip < act and 0 < in_call < act, (act, round_trip)
    assert all(p > 0 for p in result.preprocess)
    table = result.table("640 x 480")
    assert "bound: p50 overhead <= 1.0 ms" in table and "12 steps" in table, table


def test_the_command_prints_the_table_and_writes_the_quantiles(server, trained, tmp_path, capsys):
    scene, checkpoint, _ = trained
    out = tmp_path / "overhead.json"
    code = main(["overhead", "--server", server.url, "--checkpoint", checkpoint, "--scene", scene,
                 "--goal", str(GOAL), "--steps", "5", "--json", str(out)])
    assert code == 0
    assert "the client's overhead at 640 x 480 frames, 5 steps" in capsys.readouterr().out
    summary = json.loads(out.read_text())
    assert summary["overhead in the call"]["count"] == 5
    assert summary["act"]["p50"] > 0


def test_a_checkpoint_that_does_not_exist_is_an_error_not_a_table(server, trained, capsys):
    scene, _, _ = trained
    code = main(["overhead", "--server", server.url, "--checkpoint", "no-such-checkpoint",
                 "--scene", scene, "--steps", "2"])
    assert code == 1
    assert "error:" in capsys.readouterr().err
