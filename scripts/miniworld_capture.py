"""A phone walk through a room that hausr's renderer did not make, as nerfstudio's capture.

MiniWorld (Farama's 3-D interior simulator, OpenGL through pyglet) renders two textured rooms
joined by a short passage: brick and plaster walls, wooden and tiled floors, painted portraits
on the walls, a desk, a chair, boxes and a barrel. A simulated phone stands at points a cell
apart, turns in place through a full circle at each, and walks between neighbouring points,
with a hand's jitter in position and heading; each frame is written as a JPEG with its 16-bit
depth map (millimetres) and camera-to-world pose into `transforms.json`, which
`hausr scene from-capture` reads as it reads an ARKit capture through `ns-process-data`:

    pip install miniworld pillow          # and, without a display: apt install xvfb
    xvfb-run -a python scripts/miniworld_capture.py --out target/miniworld-walk \
        --exact-out target/miniworld-exact.zip
    hausr scene from-capture target/miniworld-walk -o target/miniworld-room.zip

`--exact-out` also writes the room's exact grid as a hausr scene: every cell of the walk at
its four headings, rendered at the cell's centre with no jitter and the same camera, and the
moves that MiniWorld's own collision test allows. `hausr bench capture --walk … --exact …`
walks the robot there. As a phone's walk has, one frame in ten is at another exposure and one
in twelve has motion blur (`--exposure-fraction`, `--blur-fraction`). The rooms, the walk and
the noise are fixed by `--seed`.
"""
import argparse
import io
import json
import math
import os
import zipfile

import numpy as np
from PIL import Image

import miniworld  # noqa: F401  (registers the entities' assets)
from miniworld.entity import Box, ImageFrame, MeshEnt
from miniworld.miniworld import MiniWorldEnv
from miniworld.opengl import Texture

CELL = 0.5
# Frames between two points of the walk.
WALK_FRAMES = 2
# hausr's actions, in the order of a scene's `next`.
ACTIONS = ["move_forward", "move_backward", "turn_left", "turn_right"]


class TwoRooms(MiniWorldEnv):
    """A 3.5 × 3 m room of brick and wood and a 2.5 × 2.5 m one of plaster and tiles."""

    def __init__(self, seed, **kwargs):
        self.layout_seed = seed
        super().__init__(max_episode_steps=10_000, **kwargs)

    def _gen_world(self):
        a = self.add_rect_room(0, 3.5, 0, 3, wall_tex="brick_wall", floor_tex="wood_planks",
                               ceil_tex="ceiling_tiles")
        b = self.add_rect_room(4.5, 7, 0, 2.5, wall_tex="stucco", floor_tex="floor_tiles_bw",
                               ceil_tex="ceiling_tile_noborder")
        self.connect_rooms(a, b, min_z=1.0, max_z=2.0, max_y=2.2)
        rng = np.random.default_rng(self.layout_seed)
        folder = os.path.join(os.path.dirname(miniworld.__file__), "textures", "portraits")
        portraits = sorted(os.listdir(folder))
        picks = rng.choice(len(portraits), size=4, replace=False)
        walls = [((1.75, 1.4, 0.0), -math.pi / 2), ((0.0, 1.4, 1.5), 0.0),
                 ((5.75, 1.4, 2.5), math.pi / 2), ((7.0, 1.4, 1.25), math.pi)]
        for (pos, direction), pick in zip(walls, picks):
            # The portraits are not named as `Texture.get` looks textures up (`NAME_1.png`).
            name = f"portraits/{os.path.splitext(portraits[pick])[0]}"
            Texture.tex_paths[name] = [os.path.join(folder, portraits[pick])]
            self.entities.append(ImageFrame(pos=np.array(pos), dir=direction,
                                            tex_name=name, width=0.9))
        self.place_entity(MeshEnt("office_desk", height=0.8), pos=np.array([3.0, 0, 0.45]),
                          dir=math.pi / 2)
        self.place_entity(MeshEnt("office_chair", height=1.0), pos=np.array([0.6, 0, 2.4]),
                          dir=0.3)
        self.place_entity(Box(color="red", size=0.5), pos=np.array([6.5, 0, 0.5]), dir=0.2)
        self.place_entity(Box(color="yellow", size=0.4), pos=np.array([1.7, 0, 1.6]), dir=0.6)
        self.place_entity(MeshEnt("barrel", height=0.9), pos=np.array([5.0, 0, 2.0]), dir=0.0)
        self.place_agent(pos=np.array([0.75, 0, 0.75]), dir=0.0)


def free_points(env, radius):
    """Cell centres a camera of `radius` can stand at, and their walkable neighbours."""
    points = {}
    for i in range(int(7 / CELL)):
        for j in range(int(3 / CELL)):
            p = np.array([(i + 0.5) * CELL, 0, (j + 0.5) * CELL])
            if not env.intersect(env.agent, p, radius):
                points[(i, j)] = p
    links = {key: [] for key in points}
    for (i, j), p in points.items():
        for key in [(i + 1, j), (i, j + 1)]:
            q = points.get(key)
            if q is None:
                continue
            steps = [p + (q - p) * t for t in np.linspace(0, 1, 6)]
            if not any(env.intersect(env.agent, s, radius) for s in steps):
                links[(i, j)].append(key)
                links[key].append((i, j))
    return points, links


def walk(links, start):
    """A depth-first tour of the points, stepping only between neighbours (back-tracking)."""
    tour, seen = [start], {start}

    def visit(key):
        for nxt in sorted(links[key]):
            if nxt not in seen:
                seen.add(nxt)
                tour.append(nxt)
                visit(nxt)
                tour.append(key)

    visit(start)
    return tour


def pose(env):
    """Camera-to-world in OpenGL's camera convention (+X right, +Y up, looking along -Z), as
    gluLookAt places the camera MiniWorld renders from."""
    f = env.agent.cam_dir / np.linalg.norm(env.agent.cam_dir)
    right = np.cross(f, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, f)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, up, -f, env.agent.cam_pos
    return m


def noisy(rgb, rng, args):
    """A frame as a phone's camera may take it: now and then at another exposure, or blurred
    sideways by the hand's motion, as `hausr scene walk` draws its frames."""
    if rng.random() < args.exposure_fraction:
        rgb = np.clip(rgb.astype(np.float32) * rng.uniform(0.75, 1.3), 0, 255).astype(np.uint8)
    if rng.random() < args.blur_fraction:
        length = int(rng.integers(5, 10))
        kernel = np.ones(length, dtype=np.float32) / length
        padded = np.pad(rgb.astype(np.float32), ((0, 0), (length // 2, length - 1 - length // 2),
                                                 (0, 0)), mode="edge")
        rgb = np.stack([np.apply_along_axis(lambda r: np.convolve(r, kernel, "valid"), 1,
                                            padded[:, :, c]) for c in range(3)], axis=2)
        rgb = np.clip(rgb.round(), 0, 255).astype(np.uint8)
    return rgb


def grid_direction(heading):
    """MiniWorld's `dir` that faces hausr's heading (degrees clockwise from the grid's +z).

    The grid is the one `hausr scene from-capture` puts on a capture: +z along the world's
    +Z and +x = +z × up, which is the world's -X. MiniWorld faces (cos dir, 0, -sin dir)."""
    return -math.radians(heading + 90.0)


def write_exact(env, size, points, links, cells, path, camera_height):
    """The exact grid of `cells` as a hausr scene archive (zip), written whole then renamed."""
    ids = {}
    for key in sorted(cells):
        for k in range(4):
            ids[(key, 90 * k)] = len(ids)
    hfov = 2 * math.degrees(math.atan(math.tan(math.radians(env.agent.cam_fov_y) / 2)
                                      * size[0] / size[1]))
    # The neighbouring cell (MiniWorld's columns) each heading faces: 90 is the world's -X.
    step = {0: (0, 1), 90: (-1, 0), 180: (0, -1), 270: (1, 0)}
    states = []
    tmp = path + ".tmp"
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_STORED) as archive:
        for (key, heading), sid in ids.items():
            env.agent.pos = points[key].copy()
            env.agent.dir = grid_direction(heading)
            view = f"views/{sid:05d}.png"
            buffer = io.BytesIO()
            Image.fromarray(env.render_obs()).save(buffer, format="PNG")
            archive.writestr(view, buffer.getvalue())

            def neighbour(h):
                di, dj = step[h % 360]
                other = (key[0] + di, key[1] + dj)
                return ids.get((other, heading)) if other in links[key] else None

            states.append({
                "id": sid,
                "x": -points[key][0],
                "z": points[key][2],
                "heading": heading,
                "view": view,
                "next": [neighbour(heading), neighbour(heading + 180),
                         ids[(key, (heading - 90) % 360)], ids[(key, (heading + 90) % 360)]],
            })
        manifest = {
            "format": "hausr-scene", "version": 2, "name": "miniworld-exact",
            "grid_size": CELL,
            "camera": {"fov_degrees": hfov, "height_m": camera_height, "tilt_degrees": 0.0},
            "view": {"width": size[0], "height": size[1]},
            "actions": ACTIONS, "states": states,
        }
        archive.writestr("scene.json", json.dumps(manifest))
    os.replace(tmp, path)
    return len(states)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--width", type=int, default=320)
    parser.add_argument("--height", type=int, default=240)
    parser.add_argument("--camera-height", type=float, default=1.0)
    parser.add_argument("--jitter", type=float, default=0.04, help="metres, about (s.d.)")
    parser.add_argument("--heading-jitter", type=float, default=2.0, help="degrees (s.d.)")
    parser.add_argument("--turn-frames", type=int, default=36,
                        help="frames a full turn in place (6 to 8: photos; 24 or more: video)")
    parser.add_argument("--exposure-fraction", type=float, default=0.10)
    parser.add_argument("--blur-fraction", type=float, default=0.08)
    parser.add_argument("--exact-out", help="also write the exact grid here (a .zip scene)")
    parser.add_argument("--exact-width", type=int, default=400)
    parser.add_argument("--exact-height", type=int, default=300)
    args = parser.parse_args()

    env = TwoRooms(args.seed, obs_width=args.width, obs_height=args.height)
    env.reset(seed=args.seed)
    env.agent.cam_height = args.camera_height
    env.agent.cam_fwd_disp = 0.0
    rng = np.random.default_rng(args.seed)
    points, links = free_points(env, radius=0.2)
    start = min(points)
    tour = walk(links, start)
    os.makedirs(os.path.join(args.out, "images"), exist_ok=True)
    os.makedirs(os.path.join(args.out, "depth"), exist_ok=True)
    frames = []

    def shoot(position, direction):
        env.agent.pos = position + np.array([rng.normal(0, args.jitter), 0,
                                             rng.normal(0, args.jitter)])
        env.agent.dir = direction + math.radians(rng.normal(0, args.heading_jitter))
        rgb = noisy(env.render_obs(), rng, args)
        depth = env.render_depth()[:, :, 0]
        name = f"frame_{len(frames):05d}"
        Image.fromarray(rgb).save(os.path.join(args.out, "images", name + ".jpg"), quality=92)
        mm = np.clip(depth * 1000.0, 0, 65535).astype(np.uint16)
        Image.fromarray(mm).save(os.path.join(args.out, "depth", name + ".png"))
        frames.append({
            "file_path": f"images/{name}.jpg",
            "depth_file_path": f"depth/{name}.png",
            "transform_matrix": pose(env).tolist(),
        })

    turned = set()
    heading = 0.0
    for step, key in enumerate(tour):
        if step > 0:
            before, here = points[tour[step - 1]], points[key]
            d = here - before
            heading = math.atan2(-d[2], d[0])
            for t in np.arange(1, WALK_FRAMES + 1) / (WALK_FRAMES + 1):
                shoot(before + (here - before) * t, heading)
        if key not in turned:
            turned.add(key)
            for k in range(args.turn_frames):
                shoot(points[key], heading + 2 * math.pi * k / args.turn_frames)

    focal = (args.height / 2) / math.tan(math.radians(env.agent.cam_fov_y) / 2)
    transforms = {
        "camera_model": "OPENCV",
        "fl_x": focal, "fl_y": focal, "cx": args.width / 2, "cy": args.height / 2,
        "w": args.width, "h": args.height,
        "frames": frames,
    }
    with open(os.path.join(args.out, "transforms.json.tmp"), "w") as out:
        json.dump(transforms, out)
    os.replace(os.path.join(args.out, "transforms.json.tmp"),
               os.path.join(args.out, "transforms.json"))
    print(f"{len(points)} points, {len(tour)} steps of the walk, {len(frames)} frames "
          f"in {args.out}")
    if args.exact_out:
        exact = TwoRooms(args.seed, obs_width=args.exact_width, obs_height=args.exact_height)
        exact.reset(seed=args.seed)
        exact.agent.cam_height = args.camera_height
        exact.agent.cam_fwd_disp = 0.0
        count = write_exact(exact, (args.exact_width, args.exact_height), points, links, set(tour), args.exact_out, args.camera_height)
        print(f"{count} exact states in {args.exact_out}")


if __name__ == "__main__":
    main()
