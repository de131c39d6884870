"""What the client adds to a step over the bare round trip (issue 39's bound: at most 1 ms at
p50, at 640 x 480 frames with the resize on the robot).

Each step of one episode is measured twice over, alternately:
- ``Policy.act`` on the camera frame, whole: fitting it to the camera contract, resizing and
  encoding it, the request, and reading the answer into a ``Step``. Its overhead *in the call*
  is that time less the round trip ``requests`` reports for its request;
- the same step sent as bytes built once, on the same kept-alive session: the bare round trip.
  The *paired* overhead is a step's ``act`` less the bare step sent just before it.

The first counts only what runs in this process, so the server's noise does not enter it; the
second also counts ``requests``' own preparing of a JSON body, and swings with the server."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from typing import Dict, List

import numpy as np

from . import STACK, Frame, Policy, _b64

#: The bound the figures are printed beside: milliseconds of overhead at p50.
BOUND_MS = 1.0


@dataclass
class Overhead:
    """Milliseconds a step, in the order measured."""

    act: List[float] = field(default_factory=list)
    round_trip_in_act: List[float] = field(default_factory=list)
    bare: List[float] = field(default_factory=list)
    preprocess: List[float] = field(default_factory=list)

    @property
    def in_call(self) -> List[float]:
        return [a - r for a, r in zip(self.act, self.round_trip_in_act)]

    @property
    def paired(self) -> List[float]:
        return [a - b for a, b in zip(self.act, self.bare)]

    def summary(self) -> Dict[str, Dict[str, float]]:
        """p50, p90 and the count of each series."""
        series = {
            "act": self.act, "bare round trip": self.bare, "overhead in the call": self.in_call,
            "overhead, paired": self.paired, "preprocessing alone": self.preprocess,
        }
        return {name: _quantiles(values) for name, values in series.items()}

    def table(self, frame_size: str) -> str:
        lines = [f"the client's overhead at {frame_size} frames, {len(self.act)} steps (ms)",
                 f"{'':<22}{'p50':>8}{'p90':>8}"]
        for name, q in self.summary().items():
            lines.append(f"{name:<22}{q['p50']:>8.3f}{q['p90']:>8.3f}")
        in_call = self.summary()["overhead in the call"]["p50"]
        verdict = "within" if in_call <= BOUND_MS else "over"
        lines.append(f"bound: p50 overhead <= {BOUND_MS:.1f} ms; in the call {in_call:.3f} ms, {verdict}")
        return "\n".join(lines)


def _quantiles(values: List[float]) -> Dict[str, float]:
    if not values:
        return {"p50": float("nan"), "p90": float("nan"), "count": 0}
    array = np.asarray(values)
    return {"p50": float(np.percentile(array, 50)), "p90": float(np.percentile(array, 90)),
            "count": len(values)}


def measure(policy: Policy, frame: Frame, steps: int = 200) -> Overhead:
    """``steps`` steps of one episode towards the policy's goal, each as ``act`` and as bare
    bytes. The episode is started (and warmed up) first, and again if the server ends it."""
    result = Overhead()
    transport = policy.transport
    url = transport.server + "/act"
    headers = {"Content-Type": "application/json"}
    policy.reset()
    for _ in range(STACK):
        policy.act(frame)
    for _ in range(steps):
        if policy.episode is None:
            policy.act(frame)
        started = time.perf_counter()
        gray = policy.frame(frame)
        result.preprocess.append((time.perf_counter() - started) * 1e3)
        body = json.dumps({"episode": policy.episode, "frame_raw": _b64(gray)}).encode()
        started = time.perf_counter()
        response = transport.session.post(url, data=body, headers=headers, timeout=transport.timeout)
        _ = response.content
        result.bare.append((time.perf_counter() - started) * 1e3)
        response.raise_for_status()
        started = time.perf_counter()
        policy.act(frame)
        result.act.append((time.perf_counter() - started) * 1e3)
        result.round_trip_in_act.append(transport.last_round_trip * 1e3)
    return result
