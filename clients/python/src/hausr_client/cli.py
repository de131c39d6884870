"""``hausr-client``: the robot owner's path as one command, for a machine with Python and no
Rust. ``hausr-client room`` uploads a capture folder, registers the goal photos, trains,
evaluates and sets an alias, printing what each step found and writing the ids to a JSON file.

Progress goes to stderr, what was found to stdout; any failure ends the command with status 1
and the server's reason, after the ids known so far are written."""

from __future__ import annotations

import argparse
import io
import json
import os
import sys
import time
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, TextIO

import numpy as np
from PIL import Image

from . import Policy, __version__
from .errors import CaptureFailed, GoalRefused, HausrError, JobFailed
from .overhead import measure
from .room import Client, Scene, Training
from .transport import Transport


class Bar:
    """One line of progress on stderr: redrawn in place on a terminal, else printed again only
    when it has moved a tenth (a log file stays short)."""

    def __init__(self, label: str, stream: TextIO = sys.stderr):
        self.label = label
        self.stream = stream
        self.live = stream.isatty()
        self.shown = -1.0
        self.text = ""

    def show(self, fraction: float, detail: str = "") -> None:
        fraction = min(max(fraction, 0.0), 1.0)
        filled = int(fraction * 30)
        self.text = f"{self.label} [{'#' * filled}{'.' * (30 - filled)}] {fraction * 100:3.0f}% {detail}".rstrip()
        if self.live:
            self.stream.write("\r\033[K" + self.text)
            self.stream.flush()
        elif fraction >= 1.0 or fraction - self.shown >= 0.1:
            self.stream.write(self.text + "\n")
            self.stream.flush()
        else:
            return
        self.shown = fraction

    def done(self) -> None:
        if self.live and self.text:
            self.stream.write("\n")
            self.stream.flush()


def _megabytes(n: int) -> str:
    return f"{n / 1e6:.1f} MB"


def _duration(seconds: Optional[float]) -> str:
    if seconds is None:
        return "unknown"
    seconds = max(0.0, float(seconds))
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def _job_bar(label: str, unit: Optional[str]):
    """A job callback drawing its progress, time left from its speed, and its expected time."""
    bar = Bar(label)
    status = {"last": None}

    def show(job: Dict[str, Any]) -> None:
        state = job.get("status")
        if state == "queued":
            if status["last"] != "queued":
                print(f"{label}: queued as job {job['id']}", file=sys.stderr)
            status["last"] = state
            return
        status["last"] = state
        step, total = job.get("step") or 0, job.get("total_steps") or 0
        fps = job.get("frames_per_second")
        parts = []
        if total and unit:
            parts.append(f"{step:,}/{total:,} {unit}")
        message = (job.get("metrics") or {}).get("message") if isinstance(job.get("metrics"), dict) else None
        if message:
            parts.append(str(message))
        if fps and total and state == "running":
            parts.append(f"about {_duration((total - step) / fps)} left")
        bar.show(float(job.get("progress") or 0.0), ", ".join(parts))
        if state in ("succeeded", "failed", "cancelled"):
            bar.done()

    return show


def report_lines(scene: Scene) -> List[str]:
    """What the capture's build found, as the robot's owner should check it."""
    report = scene.report
    x, z = scene.extent_m
    lines = [
        f"scene {scene.id}: {scene.states} states in {report.get('cells', '?')} cells of {report.get('grid', '?')} m",
        f"  extent        {x:.2f} × {z:.2f} m (check this against the room: a wrong scale shows here)",
    ]
    dropped = scene.dropped_cells
    if dropped:
        cells = "; ".join(
            f"({d['cell'][0]}, {d['cell'][1]}) missing {', '.join(f'{h}°' for h in d.get('missing', []))}"
            for d in dropped
        )
        lines.append(f"  dropped cells {len(dropped)}, for a heading no frame covered: {cells}")
    else:
        lines.append("  dropped cells none")
    unused = scene.unused_frames
    by_reason = ", ".join(f"{count} {reason}" for reason, count in report.get("unused_by_reason", []))
    lines.append(
        f"  unmatched     {len(unused)} of {report.get('frames_read', '?')} frames matched no state"
        + (f" ({by_reason})" if by_reason else "")
    )
    if report.get("unreachable_pairs"):
        lines.append(f"  unreachable   {report['unreachable_pairs']} ordered state pairs have no path")
    for note in report.get("notes", []):
        lines.append(f"  note          {note}")
    return lines


def _options(pairs: Sequence[str]) -> Dict[str, str]:
    options = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise SystemExit(f"hausr-client: --capture-option takes KEY=VALUE, got {pair!r}")
        options[key] = value
    return options


def _config(text: Optional[str]) -> Dict[str, Any]:
    if not text:
        return {}
    path = Path(text)
    source = path.read_text() if not text.lstrip().startswith("{") and path.is_file() else text
    try:
        value = json.loads(source)
    except ValueError as error:
        raise SystemExit(f"hausr-client: --config is a JSON object or a file holding one: {error}")
    if not isinstance(value, dict):
        raise SystemExit("hausr-client: --config is a JSON object")
    return value


def room(args: argparse.Namespace) -> int:
    out: Dict[str, Any] = {"server": args.server}

    def write() -> None:
        if args.json:
            Path(args.json).write_text(json.dumps(out, indent=2) + "\n")

    client = Client(args.server, token=args.token)
    try:
        health = client.health()
        print(f"server {args.server}: hausr {health.get('version', '?')}, {health.get('workers', '?')} workers")

        if args.scene:
            scene_row = client.http.json("GET", f"/scenes/{args.scene}")
            scene = Scene(id=scene_row["id"], job="", report=scene_row.get("capture") or {})
            print(f"scene {scene.id} '{scene_row.get('name', '')}': {scene_row.get('states')} states")
        else:
            upload = Bar("uploading")
            started: List[float] = []

            def sent(done: int, total: int) -> None:
                if not started:
                    started.append(time.monotonic())
                rate = done / max(time.monotonic() - started[0], 1e-3)
                upload.show(done / total, f"{_megabytes(done)} of {_megabytes(total)}, {_megabytes(int(rate))}/s")

            print(f"capture {args.capture}: zipping and uploading", file=sys.stderr)
            scene = client.upload_capture(
                args.capture,
                name=args.name,
                options=_options(args.capture_option),
                on_upload=sent,
                on_progress=_job_bar("building the scene", None),
            )
            upload.done()
            out["capture_job"] = scene.job
        out["scene"] = scene.id
        if scene.report:
            out["report"] = {
                "extent_m": list(scene.extent_m),
                "states": scene.states,
                "cells": scene.report.get("cells"),
                "dropped_cells": scene.dropped_cells,
                "unmatched_frames": len(scene.unused_frames),
                "unmatched_by_reason": dict(scene.report.get("unused_by_reason", [])),
            }
            for line in report_lines(scene):
                print(line)
        write()

        goals, matched, refused = [], [], []
        for photo in args.goal:
            # "a.jpg,b.jpg,…" is one goal photographed as a turn (each after a right turn).
            photos = photo.split(",")
            try:
                goal = client.register_goal(scene.id, photos if len(photos) > 1 else photo)
            except GoalRefused as refusal:
                print(f"goal {photo}: refused: {refusal.detail}")
                refused.append({"photo": photo, "detail": refusal.detail})
                continue
            pose = goal.pose
            runner = goal.runner_up
            print(
                f"goal {photo}: state {goal.state} at ({pose.get('x', 0):.2f}, {pose.get('z', 0):.2f}) m "
                f"facing {pose.get('heading', '?')}°, distance {goal.distance:.1f}/255"
                + (f" (runner-up state {runner['state']} at {runner['distance']:.1f})" if runner else "")
            )
            goals.append(goal)
            matched.append({"photo": photo, "id": goal.id, "state": goal.state, "distance": goal.distance})
        out["goals"] = matched
        out["refused_goals"] = refused
        write()
        if refused and not args.skip_refused:
            print(
                f"error: {len(refused)} goal photo(s) match no state of the room: take them again from "
                f"where the capture walked (or pass --skip-refused); rerun with --scene {scene.id} "
                f"to keep this scene",
                file=sys.stderr,
            )
            return 1
        if not goals:
            print("error: no goal photo matched the room; nothing to train towards", file=sys.stderr)
            return 1

        config = _config(args.config)
        preset = args.preset or config.get("preset")
        print(f"training towards {len(goals)} goal(s), preset {preset or 'the server default for the room'}")
        expected: Dict[str, Any] = {}
        train_bar = _job_bar("training", "frames")

        def training(job: Dict[str, Any]) -> None:
            if "told" not in expected:
                expected["told"] = True
                seconds = job.get("expected_seconds")
                # A captured room's default is the `capture` preset: say which the job got.
                got = f"preset {job['preset']}, " if job.get("preset") else ""
                print(
                    f"training: {got}expected {_duration(seconds)}" if seconds is not None
                    else f"training: {got}no expected time yet (this server has timed no job like it)",
                    file=sys.stderr,
                )
            train_bar(job)

        trained: Training = client.train(
            scene.id, goals, preset=args.preset, config=config, on_progress=training,
            method=args.method,
        )
        out["train_job"] = trained.job
        out["checkpoint"] = trained.checkpoint
        print(
            f"checkpoint {trained.checkpoint}: trained in {_duration(trained.seconds)}"
            + (f" (expected {_duration(trained.expected_seconds)})" if trained.expected_seconds is not None else "")
        )
        write()

        evaluation_config = {"episodes": args.episodes} if args.episodes else None
        evaluation = client.evaluate(
            trained.checkpoint, goals=goals, config=evaluation_config,
            on_progress=_job_bar("evaluating", "episodes"),
        )
        ids = {g.state: g.id for g in goals}
        print(f"evaluation (job {evaluation.job}), {evaluation.report.get('episodes', '?')} episodes a goal:")
        print(f"  {'goal':>10}  {'success':>7}  {'SPL':>5}  {'random walk success':>19}  {'SPL':>5}")
        rows = []
        for row in evaluation.goals:
            walk_success = "-" if row.random_success_rate is None else f"{row.random_success_rate:.2f}"
            walk_spl = "-" if row.random_spl is None else f"{row.random_spl:.3f}"
            print(f"  {'state ' + str(row.goal):>10}  {row.success_rate:7.2f}  {row.spl:5.3f}  {walk_success:>19}  {walk_spl:>5}")
            rows.append({
                "goal": row.goal, "goal_id": ids.get(row.goal), "success_rate": row.success_rate, "spl": row.spl,
                "random_success_rate": row.random_success_rate, "random_spl": row.random_spl,
            })
        out["evaluation"] = {"job": evaluation.job, "goals": rows}
        write()

        client.set_alias(args.alias, trained.checkpoint)
        out["alias"] = args.alias
        print(f"alias {args.alias} -> checkpoint {trained.checkpoint}")
        write()
        if args.json:
            print(f"wrote {args.json}")
        return 0
    except CaptureFailed as failed:
        out["failed_job"] = failed.job.get("id")
        write()
        print(f"error: the capture could not be built: {failed.detail}", file=sys.stderr)
        return 1
    except JobFailed as failed:
        out["failed_job"] = failed.job.get("id")
        write()
        print(f"error: {failed.detail}", file=sys.stderr)
        return 1
    except HausrError as error:
        write()
        print(f"error: {error.detail}", file=sys.stderr)
        return 1
    except OSError as error:
        write()
        print(f"error: {error}", file=sys.stderr)
        return 1
    finally:
        client.close()


def overhead(args: argparse.Namespace) -> int:
    """``hausr-client overhead``: the client's milliseconds a step over the bare round trip."""
    transport = Transport(args.server, token=args.token)
    try:
        if args.photo:
            image = Image.open(args.photo).convert("RGB")
        else:
            view = transport.request("GET", f"/scenes/{args.scene}/states/{args.goal}/view")
            image = Image.open(io.BytesIO(view.content)).convert("RGB")
        frame = np.asarray(image.resize((args.width, args.height), Image.BILINEAR))
        policy = Policy(args.server, checkpoint=args.checkpoint, scene=args.scene, goal=args.goal,
                        token=args.token, camera_fov=args.camera_fov)
        result = measure(policy, frame, steps=args.steps)
    except HausrError as error:
        print(f"error: {error.detail}", file=sys.stderr)
        return 1
    finally:
        transport.close()
    print(result.table(f"{args.width} x {args.height}"))
    if args.json:
        Path(args.json).write_text(json.dumps(result.summary(), indent=2) + "\n")
    return 0


def parser() -> argparse.ArgumentParser:
    top = argparse.ArgumentParser(
        prog="hausr-client",
        description="A robot owner's path on a hausr server: room takes a capture folder to a trained, "
        "evaluated policy under an alias.",
    )
    top.add_argument("--version", action="version", version=f"hausr-client {__version__}")
    commands = top.add_subparsers(dest="command", required=True)
    r = commands.add_parser(
        "room",
        help="capture folder to a trained, evaluated, aliased policy",
        description="Upload a capture folder, register goal photos, train, evaluate and set an alias.",
    )
    r.add_argument("--server", default=os.environ.get("HAUSR_SERVER", "http://127.0.0.1:8080"),
                   help="the hausr server (default: HAUSR_SERVER, else http://127.0.0.1:8080)")
    source = r.add_mutually_exclusive_group(required=True)
    source.add_argument("--capture", metavar="DIR", help="a capture folder: nerfstudio, COLMAP or an odometry log")
    source.add_argument("--scene", metavar="ID", help="a scene already on the server, instead of a capture")
    r.add_argument("--goal", metavar="PHOTO", action="append", required=True, help="a goal photo (repeat for more); PHOTO,PHOTO,… is one goal photographed as a turn, each after a right turn in place (up to 4)")
    r.add_argument("--alias", required=True, help="the alias the trained checkpoint gets")
    r.add_argument("--preset", help="the training preset (default: the server's)")
    r.add_argument("--method", choices=["hausr", "baseline", "planner"], default="hausr",
                   help="hausr (default) or baseline train a network; planner maps the scene and walks it with no training")
    r.add_argument("--token", help="the server's API token (default: HAUSR_API_TOKEN)")
    r.add_argument("--json", metavar="OUT", help="write the scene, goal, checkpoint and alias ids here")
    r.add_argument("--name", help="the scene's name (default: the capture folder's)")
    r.add_argument("--capture-option", metavar="KEY=VALUE", action="append", default=[],
                   help="a build option of POST /scenes, e.g. camera_height=1.1 or capture_fov=70 (repeat for more)")
    r.add_argument("--config", metavar="JSON",
                   help="overrides of the training job's settings, as POST /jobs's config (a JSON object or a file)")
    r.add_argument("--episodes", type=int, help="evaluation episodes a goal (default: the server's)")
    r.add_argument("--skip-refused", action="store_true",
                   help="train on the goal photos that matched when some did not (default: stop before training)")
    r.set_defaults(run=room)

    o = commands.add_parser(
        "overhead",
        help="the client's milliseconds a step over the bare round trip",
        description="Steps one /act episode with Policy.act on a camera-sized frame and as prebuilt bytes, "
        "alternately, and prints the client's overhead (p50, p90) beside the 1 ms bound.",
    )
    o.add_argument("--server", default=os.environ.get("HAUSR_SERVER", "http://127.0.0.1:8080"),
                   help="the hausr server (default: HAUSR_SERVER, else http://127.0.0.1:8080)")
    o.add_argument("--checkpoint", required=True, help="the checkpoint (id or alias) to step")
    o.add_argument("--scene", required=True, help="the room the checkpoint walks")
    o.add_argument("--goal", type=int, default=0, help="the goal state (default 0)")
    o.add_argument("--photo", help="the camera frame (default: the goal state's view, resized)")
    o.add_argument("--width", type=int, default=640, help="the frame's width (default 640)")
    o.add_argument("--height", type=int, default=480, help="the frame's height (default 480)")
    o.add_argument("--camera-fov", type=float, help="the camera's horizontal field of view, degrees")
    o.add_argument("--steps", type=int, default=200, help="steps measured (default 200)")
    o.add_argument("--token", help="the server's API token (default: HAUSR_API_TOKEN)")
    o.add_argument("--json", metavar="OUT", help="write the quantiles here")
    o.set_defaults(run=overhead)
    return top


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = parser().parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
