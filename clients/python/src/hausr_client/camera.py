"""The camera contract, applied on the robot: a checkpoint's model has only seen views of one
aspect ratio and horizontal field of view, so a frame of another shape is either cropped to
them (when the robot's own field of view is known) or refused, never squashed silently.

Frames are taken as pinhole images with square pixels and the optical axis at their centre,
which is what the scene's views are (docs/scene-format.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Tuple

from .errors import CameraMismatch

#: How far a frame's aspect ratio may be from the contract's, relative, before it is refused:
#: wide enough for sensors a few rows off a round ratio, narrow enough that 4:3 is not 16:9.
ASPECT_TOLERANCE = 0.02
#: Fields of view this close (degrees) are the same lens: no crop.
FOV_TOLERANCE = 0.5

Box = Tuple[int, int, int, int]


@dataclass(frozen=True)
class Expectation:
    """What one room's views were: their size and horizontal field of view (``None`` when the
    scene does not record its camera)."""

    room: str
    width: int
    height: int
    fov_degrees: Optional[float]

    @property
    def aspect(self) -> float:
        return self.width / self.height

    def describe(self) -> str:
        fov = f", {self.fov_degrees:.1f}° wide" if self.fov_degrees is not None else ""
        return f"the views of room {self.room!r} are {self.width}×{self.height} (aspect {self.aspect:.3f}{fov})"


def expectation(contract: Optional[Dict[str, Any]], scene: Optional[str]) -> Optional[Expectation]:
    """The camera a checkpoint's contract expects for ``scene`` (or its only room, or the one
    camera all its rooms share); ``None`` when the contract does not say (an old server, a
    scene that records no view size, rooms that differ and no scene named)."""
    if not contract:
        return None
    rooms: List[Dict[str, Any]] = [r for r in contract.get("rooms") or [] if isinstance(r, dict)]
    if scene is not None:
        named = [r for r in rooms if r.get("scene") == scene]
        if named:
            rooms = named
    found = {_of(room) for room in rooms}
    found.discard(None)
    if len(found) != 1:
        return None
    return found.pop()


def _of(room: Dict[str, Any]) -> Optional[Expectation]:
    width, height = room.get("view_width"), room.get("view_height")
    if not width or not height:
        return None
    camera = room.get("camera") or {}
    fov = camera.get("fov_degrees")
    return Expectation(
        room=str(room.get("name") or room.get("scene") or "?"),
        width=int(width),
        height=int(height),
        fov_degrees=float(fov) if fov is not None else None,
    )


def fit(size: Tuple[int, int], expected: Expectation, camera_fov: Optional[float]) -> Optional[Box]:
    """The centred crop (left, top, right, bottom) that gives a frame of ``size`` the expected
    aspect ratio and field of view, or ``None`` when the whole frame fits as it is.

    With the camera's horizontal field of view ``camera_fov`` (degrees), a wider camera is
    cropped to the contract's field of view; without it only the aspect ratio can be checked.
    Anything that cannot be made to fit raises ``CameraMismatch`` saying what differs."""
    width, height = size
    aspect = width / height
    if camera_fov is None or expected.fov_degrees is None:
        if abs(aspect / expected.aspect - 1) > ASPECT_TOLERANCE:
            hint = (
                "give camera_fov= (the camera's horizontal field of view, degrees) to crop to it, "
                if expected.fov_degrees is not None
                else ""
            )
            raise CameraMismatch(
                f"a {width}×{height} frame (aspect {aspect:.3f}) does not fit the checkpoint: "
                f"{expected.describe()}, and squashing it would distort what the policy sees; "
                f"{hint}or send frames of aspect {expected.aspect:.3f}"
            )
        return None
    if not 0 < camera_fov < 180:
        raise ValueError(f"camera_fov is a horizontal field of view in degrees, got {camera_fov}")
    if abs(camera_fov - expected.fov_degrees) <= FOV_TOLERANCE and abs(aspect / expected.aspect - 1) <= ASPECT_TOLERANCE:
        return None
    # A pinhole's half-width at unit depth is tan(fov / 2): the crop keeps the contract's share
    # of it, and the contract's aspect ratio gives the height from the width.
    share = math.tan(math.radians(expected.fov_degrees) / 2) / math.tan(math.radians(camera_fov) / 2)
    crop_width = width * share
    crop_height = crop_width / expected.aspect
    if crop_width > width * (1 + ASPECT_TOLERANCE):
        raise CameraMismatch(
            f"the camera is {camera_fov:.1f}° wide and {expected.describe()}: a narrower camera "
            f"cannot be widened by cropping; use a lens of at least {expected.fov_degrees:.1f}°"
        )
    if crop_height > height * (1 + ASPECT_TOLERANCE):
        vertical = math.degrees(2 * math.atan(math.tan(math.radians(camera_fov) / 2) / aspect))
        needed = math.degrees(2 * math.atan(math.tan(math.radians(expected.fov_degrees) / 2) / expected.aspect))
        raise CameraMismatch(
            f"a {width}×{height} frame {camera_fov:.1f}° wide is {vertical:.1f}° high and "
            f"{expected.describe()}, {needed:.1f}° high: the camera sees too little vertically "
            f"to crop to the contract"
        )
    crop_width = min(crop_width, width)
    crop_height = min(crop_height, height)
    left = round((width - crop_width) / 2)
    top = round((height - crop_height) / 2)
    right = left + max(1, round(crop_width))
    bottom = top + max(1, round(crop_height))
    return (left, top, min(right, width), min(bottom, height))
