"""Stable-Baselines3 PPO on a hausr scene: the off-the-shelf comparison of `hausr bench learn`.

What a user gets without hausr: SB3's PPO with its CnnPolicy (the Nature CNN) and default
hyperparameters, the goal image stacked onto the four state frames as a fifth input channel,
16 environments, on the same scene, goals, rewards (+1 at the goal, -0.01 a step, episodes
capped at 5,000 steps) and wall-clock budget as hausr. Evaluation is hausr's: per goal,
episodes from uniformly drawn starts with 0 < distance < inf, success within 500 steps, the
sampled policy, success rate / SPL / length over shortest, a uniformly random policy's figures
on the same starts beside them.

    make sb3   # stable-baselines3, gymnasium and h5py, pinned, into .venv
    hausr scene generate --layout bathroom -o target/bathroom.h5
    .venv/bin/python src/bench/python/sb3_ppo.py --scene target/bathroom.h5 \\
        --trained 0,179,166,62,30 --unseen 1,154,78,... --minutes 20

The trained/unseen goal lists are the ones `hausr bench learn` prints. `--reward-shaping C`
adds hausr's `reward_shaping`: C * (d(s, g) - 0.99 d(s', g)), d the shortest-path steps (PPO's
gamma is 0.99 too), so the two can be compared on the same shaped rewards.
"""
import argparse
import json
import time

import gymnasium as gym
import h5py
import numpy as np
import torch
import torch.nn.functional as F
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv

STACK = 4
GOAL_REWARD = 1.0
STEP_REWARD = -0.01
TRAINING_MAX_STEPS = 5000
EVALUATION_MAX_STEPS = 500
GAMMA = 0.99  # SB3 PPO's default, and hausr's


class Scene:
    """A Zhu et al. HDF5 dump, its views preprocessed as hausr does (Rec. 709 luma, then a
    triangle-filtered resize)."""

    def __init__(self, path, resolution):
        with h5py.File(path, "r") as f:
            observation = np.asarray(f["observation"])
            self.graph = np.asarray(f["graph"]).astype(np.int64)
            self.distance = np.asarray(f["shortest_path_distance"]).astype(np.int64)
        rgb = torch.from_numpy(observation).float()
        luma = rgb[..., 0] * 0.2126 + rgb[..., 1] * 0.7152 + rgb[..., 2] * 0.0722
        small = F.interpolate(luma.unsqueeze(1), size=(resolution, resolution), mode="bilinear",
                              antialias=True, align_corners=False)
        self.frames = small.squeeze(1).round().clamp(0, 255).to(torch.uint8).numpy()
        self.states = len(self.frames)

    def next_state(self, state, action):
        nxt = self.graph[state, action]
        return state if nxt < 0 else int(nxt)

    def starts(self, goal):
        d = self.distance[:, goal]
        return np.flatnonzero((d > 0) & (d < self.states * 4))


class NavEnv(gym.Env):
    """One agent, goals taken round-robin from `goals` by environment index."""

    def __init__(self, scene, goals, index, seed, shaping=0.0):
        self.scene, self.goal = scene, goals[index % len(goals)]
        self.shaping = shaping
        self.starts = scene.starts(self.goal)
        r = scene.frames.shape[1]
        self.observation_space = gym.spaces.Box(0, 255, (STACK + 1, r, r), np.uint8)
        self.action_space = gym.spaces.Discrete(4)
        self.rng = np.random.default_rng(seed + index)

    def _obs(self):
        return np.concatenate([self.scene.frames[self.history], self.scene.frames[[self.goal]]])

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.state = int(self.rng.choice(self.starts))
        self.history = [self.state] * STACK
        self.steps = 0
        return self._obs(), {}

    def step(self, action):
        before = self.scene.distance[self.state, self.goal]
        self.state = self.scene.next_state(self.state, int(action))
        self.history = self.history[1:] + [self.state]
        self.steps += 1
        reached = self.state == self.goal
        reward = GOAL_REWARD if reached else STEP_REWARD
        after = self.scene.distance[self.state, self.goal]
        if self.shaping > 0 and before >= 0 and after >= 0:
            reward += self.shaping * (before - GAMMA * after)
        return self._obs(), reward, reached, self.steps >= TRAINING_MAX_STEPS and not reached, {}


def evaluate(scene, goals, episodes, seed, act):
    """Runs `episodes` per goal in one batch; `act(obs [N,5,R,R] uint8) -> actions [N]`.
    Returns per-goal (success_rate, spl, length_ratio or None)."""
    rng = np.random.default_rng(seed)
    goal_of, state, shortest = [], [], []
    for g in goals:
        starts = rng.choice(scene.starts(g), size=episodes)
        goal_of += [g] * episodes
        state += list(starts)
        shortest += [scene.distance[s, g] for s in starts]
    goal_of, state, shortest = np.array(goal_of), np.array(state), np.array(shortest)
    history = np.repeat(state[:, None], STACK, 1)
    length = np.zeros(len(state), np.int64)
    done = np.zeros(len(state), bool)
    for _ in range(EVALUATION_MAX_STEPS):
        live = np.flatnonzero(~done)
        if len(live) == 0:
            break
        obs = np.concatenate([scene.frames[history[live]], scene.frames[goal_of[live]][:, None]], 1)
        actions = act(obs)
        nxt = scene.graph[state[live], actions]
        state[live] = np.where(nxt < 0, state[live], nxt)
        history[live] = np.concatenate([history[live, 1:], state[live, None]], 1)
        length[live] += 1
        done[live] = state[live] == goal_of[live]
    rows = {}
    for g in goals:
        m = goal_of == g
        ok = done[m]
        spl = np.where(ok, shortest[m] / np.maximum(length[m], shortest[m]), 0.0)
        ratio = float(np.mean(length[m][ok] / shortest[m][ok])) if ok.any() else None
        rows[int(g)] = (float(ok.mean()), float(spl.mean()), ratio)
    return rows


def mean_rows(rows):
    success = float(np.mean([r[0] for r in rows.values()]))
    spl = float(np.mean([r[1] for r in rows.values()]))
    ratios = [r[2] for r in rows.values() if r[2] is not None]
    return success, spl, (float(np.mean(ratios)) if ratios else None)


class Budget(BaseCallback):
    """Stops after `minutes` of training (evaluation excluded), evaluating every `every` frames."""

    def __init__(self, minutes, every, on_evaluate):
        super().__init__()
        self.budget, self.every, self.on_evaluate = minutes * 60.0, every, on_evaluate
        self.trained_for, self.next_eval = 0.0, every

    def _on_training_start(self):
        self.resumed = time.perf_counter()

    def _on_step(self):
        elapsed = self.trained_for + time.perf_counter() - self.resumed
        if self.num_timesteps >= self.next_eval or elapsed >= self.budget:
            self.trained_for = elapsed
            self.next_eval += self.every
            self.on_evaluate(self.num_timesteps, elapsed / 60.0)
            self.resumed = time.perf_counter()
        return elapsed < self.budget


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scene", required=True)
    p.add_argument("--trained", required=True, help="comma-separated goal states")
    p.add_argument("--unseen", required=True, help="comma-separated goal states")
    p.add_argument("--minutes", type=float, default=20.0)
    p.add_argument("--resolution", type=int, default=42)
    p.add_argument("--envs", type=int, default=16)
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--evaluate-every", type=int, default=600_000, help="frames between evaluations")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--reward-shaping", type=float, default=0.0,
                   help="potential-based shaping coefficient, as hausr's reward_shaping")
    p.add_argument("--json-out")
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    trained = [int(g) for g in a.trained.split(",")]
    unseen = [int(g) for g in a.unseen.split(",")]
    scene = Scene(a.scene, a.resolution)
    env = DummyVecEnv([(lambda i=i: NavEnv(scene, trained, i, a.seed, a.reward_shaping)) for i in range(a.envs)])
    model = PPO("CnnPolicy", env, seed=a.seed, verbose=0, device="cpu")

    random_rng = np.random.default_rng(a.seed + 1)
    random_trained = mean_rows(evaluate(scene, trained, a.episodes, a.seed, lambda o: random_rng.integers(0, 4, len(o))))
    random_unseen = mean_rows(evaluate(scene, unseen, a.episodes, a.seed + 1, lambda o: random_rng.integers(0, 4, len(o))))
    rows = []

    def act(obs):
        with torch.no_grad():
            t = torch.as_tensor(obs, dtype=torch.float32) / 255.0
            dist = model.policy.get_distribution(t)
            return dist.get_actions(deterministic=False).numpy()

    def on_evaluate(frames, minutes):
        t = mean_rows(evaluate(scene, trained, a.episodes, a.seed, act))
        u = mean_rows(evaluate(scene, unseen, a.episodes, a.seed + 1, act))
        row = dict(method="sb3-ppo", frames=int(frames), minutes=minutes,
                   trained_success=t[0], trained_spl=t[1], trained_length_ratio=t[2],
                   unseen_success=u[0], unseen_spl=u[1], unseen_length_ratio=u[2],
                   random_trained_success=random_trained[0], random_trained_spl=random_trained[1],
                   random_unseen_success=random_unseen[0], random_unseen_spl=random_unseen[1])
        rows.append(row)
        ratio = lambda r: "    -" if r is None else f"{r:5.2f}"
        print(f"sb3-ppo  {frames:>8} {minutes:6.1f} | {t[0]:5.2f} {t[1]:5.3f} {ratio(t[2])} | "
              f"{u[0]:5.2f} {u[1]:5.3f} {ratio(u[2])} | random {random_trained[0]:5.2f} {random_trained[1]:5.3f}"
              f" | random {random_unseen[0]:5.2f} {random_unseen[1]:5.3f}", flush=True)

    print("method     frames    min | trained: success SPL len/short | unseen: success SPL len/short"
          " | random trained: success SPL | random unseen: success SPL", flush=True)
    model.learn(total_timesteps=10**12, callback=Budget(a.minutes, a.evaluate_every, on_evaluate))
    if a.json_out:
        with open(a.json_out, "w") as f:
            json.dump(rows, f, indent=2)


if __name__ == "__main__":
    main()
