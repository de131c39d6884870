"""hausr-client against a real ``hausr serve`` (conftest.py): a whole episode in a generated
room, the errors, the retry on a busy server, lost episodes and resets."""

from __future__ import annotations

import threading
import uuid

import numpy as np
import pytest
from PIL import Image

import hausr_client
from hausr_client import EpisodeLost, NotFound, Policy, Unauthorized, Unprocessable, navigate, preprocess

from conftest import ACTIONS, GOAL, Server


def farthest_starts(room, goal, count):
    """The `count` states farthest from the goal that can reach it, farthest first."""
    dist = room.distances_to(goal)
    reachable = [s for s, d in enumerate(dist) if d]
    return sorted(reachable, key=lambda s: (-dist[s], s))[:count]


def random_walk_success(room, goal, start, max_steps, episodes=400, seed=0):
    """How often a uniformly random walk from `start` reaches the goal within `max_steps`."""
    rng = np.random.default_rng(seed)
    reached = 0
    for _ in range(episodes):
        state = start
        for _ in range(max_steps):
            state = room.step(state, ACTIONS[rng.integers(4)])
            if state == goal:
                reached += 1
                break
    return reached / episodes


def test_a_whole_episode_reaches_the_goal_and_stops_on_arrived(server, trained):
    scene, checkpoint, room = trained
    policy = Policy(server.url, checkpoint=checkpoint, scene=scene, goal=room.views[GOAL])
    # Sampled, as evaluation acts by default: a briefly trained greedy policy can cycle.
    policy.sample = True
    dist = room.distances_to(GOAL)
    reached = 0
    starts = farthest_starts(room, GOAL, 3)
    for state in starts:
        # A budget a random walk from this far rarely meets: the policy has to be going there.
        budget = 3 * dist[state]
        assert random_walk_success(room, GOAL, state, budget) < 0.35, (state, budget)
        policy.reset()

        def step(action, _box=[state]):
            if action is not None:
                _box[0] = room.step(_box[0], action)
            return room.views[_box[0]]

        result = navigate(policy, step, max_steps=budget)
        end = step(None)
        if result.arrived:
            # Stopped on arrived: it must be at the goal (the frame is the goal's).
            assert np.array_equal(end, room.views[GOAL]), f"arrived away from the goal, start {state}"
            reached += 1
        assert result.last.episode is not None
        assert result.last.checkpoint == checkpoint
    print(f"reached the goal and stopped in {reached} of {len(starts)} episodes from {starts}")
    assert reached >= 2, f"reached the goal and stopped in {reached} of {len(starts)} episodes from {starts}"
    latency = policy.latency()
    assert latency["count"] > 3 and 0 < latency["p50"] <= latency["p99"]


def test_one_frame_per_step_after_the_first(server, trained):
    scene, checkpoint, room = trained
    policy = Policy(server.url, checkpoint=checkpoint, scene=scene, goal=GOAL)
    first = policy.act(room.views[0])
    episode = first.episode
    assert episode is not None
    frames = [room.views[s] for s in (1, 2, 3, 4)]
    for frame in frames:
        step = policy.act(frame)
        assert step.episode == episode
    # The server's window now holds views 1..4: a four-frame request of those answers the same.
    r = policy.resolution
    raw = b"".join(preprocess(f, r) for f in frames)
    import base64

    direct = server.http.post(f"{server.url}/act", json={
        "checkpoint": checkpoint, "scene": scene, "goal": {"state": GOAL},
        "frames_raw": base64.b64encode(raw).decode()}).json()
    assert np.allclose(direct["probabilities"], step.probabilities, atol=1e-6)
    assert direct["arrived"] == step.arrived


def test_version_3_normalises_brightness_and_contrast():
    # Version 3 is version 2 brought to mean 128 and deviation 32: the same frame at 0.7 of
    # its exposure comes out within a grey level of it; version 2 keeps the exposure.
    y, x = np.mgrid[0:48, 0:64]
    gray = 40 + 2 * x + (y // 8) * 6
    frame = np.stack([gray, gray * 0.9, gray * 0.8], axis=-1).astype(np.uint8)
    darker = (frame.astype(np.float64) * 0.7).round().astype(np.uint8)
    v3 = np.frombuffer(preprocess(frame, 16, version=3), dtype=np.uint8).astype(int)
    v3_dark = np.frombuffer(preprocess(darker, 16, version=3), dtype=np.uint8).astype(int)
    assert abs(v3.mean() - 128) < 1 and abs(v3.std() - 32) < 1
    assert np.abs(v3 - v3_dark).max() <= 2
    v2 = np.frombuffer(preprocess(frame, 16), dtype=np.uint8).astype(int)
    v2_dark = np.frombuffer(preprocess(darker, 16), dtype=np.uint8).astype(int)
    assert np.abs(v2 - v2_dark).mean() > 20
    assert preprocess(frame, 16, version=3) == hausr_client.normalise(preprocess(frame, 16))
    with pytest.raises(ValueError, match="version 5"):
        preprocess(frame, 16, version=5)


def test_version_4_is_the_rgb_frame_resized_whole_in_colour():
    rng = np.random.default_rng(4)
    rgb = rng.integers(0, 256, (72, 96, 3), dtype=np.uint8)
    want = Image.fromarray(rgb).resize((24, 24), Image.BILINEAR).tobytes()
    assert len(want) == 24 * 24 * 3
    assert preprocess(rgb, 24, version=4) == want
    assert preprocess(rgb[:, :, ::-1], 24, colour="bgr", version=4) == want
    assert preprocess(Image.fromarray(rgb).convert("RGBA"), 24, version=4) == want


def test_an_encoder_checkpoint_is_driven_in_colour(server, trained, encoder_checkpoint):
    # The goal state's own view is at distance 0 from the server's colour frame of that state
    # only if the client's version 4 is the server's (measured: 0.0; the bound leaves room for
    # another CPU's resize kernels); a step then sends its frame in colour.
    scene, _, room = trained
    policy = Policy(server.url, checkpoint=encoder_checkpoint, scene=scene, goal=GOAL)
    first = policy.act(Image.fromarray(room.views[GOAL]))
    assert (policy.preprocessing, policy.resolution) == (4, 96)
    assert first.raw["arrival"]["distance"] <= 0.5, first.raw["arrival"]
    assert first.arrived
    second = policy.act(room.views[GOAL - 1])
    assert second.episode == first.episode and sum(second.probabilities) == pytest.approx(1.0, abs=1e-4)
    assert second.raw["arrival"]["distance"] > 0.0


def test_every_kind_of_frame_preprocesses_as_its_rgb_image():
    # The definition is Pillow's: an RGB image's luma, resized whole. A BGR or RGBA array, a
    # crop of one, a PIL image in another mode give the same bytes as the RGB frame they show.
    rng = np.random.default_rng(3)
    rgb = rng.integers(0, 256, (120, 160, 3), dtype=np.uint8)
    alpha = rng.integers(0, 256, (120, 160, 1), dtype=np.uint8)

    def defined(array: np.ndarray, r: int) -> bytes:
        return Image.fromarray(np.ascontiguousarray(array)).convert("L").resize((r, r), Image.BILINEAR).tobytes()

    for r in (36, 48):
        want = defined(rgb, r)
        assert preprocess(rgb, r) == want
        assert preprocess(rgb[:, :, ::-1], r, colour="bgr") == want
        assert preprocess(np.concatenate([rgb, alpha], axis=2), r) == want
        assert preprocess(np.concatenate([rgb[:, :, ::-1], alpha], axis=2), r, colour="bgr") == want
        assert preprocess(Image.fromarray(rgb).convert("RGBA"), r) == want
        assert preprocess(np.asarray(Image.fromarray(rgb).convert("L")), r) == defined(rgb, r)
        assert preprocess(rgb, r, crop=(20, 10, 140, 100)) == defined(rgb[10:100, 20:140], r)
        assert preprocess(rgb[:, :, ::-1], r, colour="bgr", crop=(20, 10, 140, 100)) == defined(rgb[10:100, 20:140], r)


def test_preprocessing_matches_the_servers(server, trained):
    # The client's frame of a view against the server's: the goal state's own view sent as
    # an image is at distance 0 from the goal state's frame only if both preprocess alike.
    scene, checkpoint, room = trained
    policy = Policy(server.url, checkpoint=checkpoint, scene=scene, goal=GOAL)
    step = policy.act(Image.fromarray(room.views[GOAL]))
    assert step.raw["arrival"]["distance"] <= 1.0, step.raw["arrival"]
    assert step.arrived


def test_an_alias_pins_the_model_and_the_answer_says_so(server, trained):
    scene, checkpoint, room = trained
    put = server.http.put(f"{server.url}/aliases/robot-prod", json={"checkpoint": checkpoint})
    assert put.status_code in (200, 201), put.text
    policy = Policy(server.url, alias="robot-prod", scene=scene, goal=GOAL)
    step = policy.act(room.views[0])
    assert step.checkpoint == checkpoint
    assert step.raw["chosen_by"] == "alias 'robot-prod'"
    # By scene alone, the answer says why its checkpoint was chosen.
    by_scene = Policy(server.url, scene=scene, goal=GOAL).act(room.views[0])
    assert by_scene.raw["chosen_by"].startswith("scene:")


def test_errors_are_typed_and_carry_the_detail(server, trained):
    scene, checkpoint, room = trained
    with pytest.raises(NotFound) as missing:
        Policy(server.url, checkpoint=str(uuid.uuid4()), goal=GOAL)
    assert "no checkpoint" in missing.value.detail
    with pytest.raises(NotFound):
        Policy(server.url, alias="no-such-alias", goal=GOAL)
    policy = Policy(server.url, checkpoint=checkpoint, scene=scene, goal=len(room))
    with pytest.raises(Unprocessable) as bad_goal:
        policy.act(room.views[0])
    assert "not in scene" in bad_goal.value.detail, bad_goal.value.detail
    # A 4xx is never retried.
    assert policy.retried == 0
    with pytest.raises(ValueError):
        policy.act(np.zeros((10, 10, 2), dtype=np.uint8))


def test_a_lost_episode_is_started_again_from_the_window(server, trained):
    scene, checkpoint, room = trained
    policy = Policy(server.url, checkpoint=checkpoint, scene=scene, goal=GOAL)
    for s in (0, 1, 2):
        policy.act(room.views[s])
    # As after a restart or on another replica: an episode this server does not know.
    policy._episode = str(uuid.uuid4())
    # The server says so, as the typed error the client recovers from.
    with pytest.raises(EpisodeLost):
        policy._request("POST", "/act", {"episode": policy._episode, "frame_raw": ""},
                        episode_step=True)
    lost = policy._episode
    step = policy.act(room.views[3])
    assert policy.recovered == 1
    assert step.episode not in (None, lost)


def test_reset_starts_a_new_episode_and_may_change_the_goal(server, trained):
    scene, checkpoint, room = trained
    policy = Policy(server.url, checkpoint=checkpoint, scene=scene, goal=GOAL)
    first = policy.act(room.views[0]).episode
    policy.reset()
    assert policy.episode is None
    second = policy.act(room.views[0]).episode
    assert second != first
    # A new goal: at the new goal's view, it has arrived; at the old one's, not.
    other = (GOAL + 9) % len(room)
    policy.reset(goal=room.views[other])
    assert policy.act(room.views[other]).arrived
    policy.reset(goal=room.views[other])
    assert not policy.act(room.views[GOAL]).arrived


def test_a_busy_server_is_retried(server, trained):
    # The server's /act queue holds one request: 16 robots at once meet 503 and retry.
    scene, checkpoint, room = trained
    policies = [Policy(server.url, checkpoint=checkpoint, scene=scene, goal=GOAL, retries=20)
                for _ in range(16)]
    errors = []

    def robot(policy):
        try:
            for s in range(20):
                policy.act(room.views[s % len(room)])
        except Exception as e:  # noqa: BLE001 - reported below
            errors.append(e)

    for _ in range(10):
        threads = [threading.Thread(target=robot, args=(p,)) for p in policies]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        if sum(p.retried for p in policies):
            break
    assert not errors, errors
    assert sum(p.retried for p in policies) > 0, "no request met a full queue"


def test_an_incompatible_version_is_refused(server, monkeypatch):
    monkeypatch.setattr(hausr_client, "SUPPORTED_SERVERS", ("9.9",))
    with pytest.raises(hausr_client.IncompatibleServer):
        Policy(server.url, scene=str(uuid.uuid4()), goal=0)


def test_the_token_is_read_from_hausr_api_token(work, monkeypatch):
    """A server that wants a token refuses a client without one; the client reads it from
    HAUSR_API_TOKEN when none is given, as `hausr robot` does."""
    (work / "guarded").mkdir()
    guarded = Server(work / "guarded", "--api-token", "s3cret")
    try:
        frame = np.zeros((48, 64, 3), np.uint8)
        missing = str(uuid.uuid4())
        monkeypatch.delenv("HAUSR_API_TOKEN", raising=False)
        with pytest.raises(Unauthorized):
            Policy(guarded.url, checkpoint=missing, goal=0).act(frame)
        monkeypatch.setenv("HAUSR_API_TOKEN", "s3cret")
        with pytest.raises(NotFound):
            Policy(guarded.url, checkpoint=missing, goal=0).act(frame)
        # A token given outright wins over the variable.
        with pytest.raises(Unauthorized):
            Policy(guarded.url, checkpoint=missing, goal=0, token="wrong").act(frame)
    finally:
        guarded.stop()


def test_a_planner_walks_the_room_with_no_training_and_says_where_it_is(server, trained):
    from hausr_client.room import Client

    scene, _, room = trained
    planner = Client(server.url).train(scene, [GOAL], method="planner")
    policy = Policy(server.url, checkpoint=planner.checkpoint, scene=scene, goal=GOAL)
    dist = room.distances_to(GOAL)
    for state in farthest_starts(room, GOAL, 3):
        policy.reset()

        def step(action, _box=[state]):
            if action is not None:
                _box[0] = room.step(_box[0], action)
            return room.views[_box[0]]

        # Within a few steps of the shortest path: the planner is not searching at random.
        result = navigate(policy, step, max_steps=dist[state] + 6)
        assert result.arrived, f"no arrival from {state} in {dist[state] + 6} steps"
        assert np.array_equal(step(None), room.views[GOAL]), f"arrived away from the goal, start {state}"
        last = result.last
        assert last.value is None
        assert last.localisation is not None and last.localisation["state"] == GOAL, last.localisation
    with pytest.raises(ValueError):
        Client(server.url).train(scene, [GOAL], method="walk")
