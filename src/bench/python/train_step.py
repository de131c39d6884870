"""The hausr training step written in PyTorch, for `hausr bench train` to compare against.

Same networks (the paper's siamese actor-critic: 3 convolutions 8/4/3 with strides 4/2/1,
FC to 512, state ⊕ goal → FC-1024 → FC-512 → scene FC-512 → π, V (FC-512), ψ (FC-512)), same
batch (agents × t_max), same work per update: t_max acting forwards without gradient at batch
`agents`, then `epochs` × `minibatches` forward+backward passes and RMSProp steps.
HAUSR's extra work is included: φ(s_{t+1}) from the (frozen) state-representation encoder for
every sample (hausr remembers φ per distinct stack instead, `src/train/phi_cache.rs`), one
RMSProp step of the reward network (ω over the goal frames, r ≈ φ·ω), and the pose heads'
losses (linear heads on the state and goal features and on the fused features). `--goals` is
the number of distinct goals per rollout, each embedded with gradients in every minibatch:
`hausr bench train` prints the count its run had (the trained goals and the auxiliary ones).
Prints training frames/s. Run with the project's venv:
`.venv/bin/python src/bench/python/train_step.py`.
"""
import argparse
import time

import torch
from torch import nn


class Tower(nn.Module):
    def __init__(self, channels, resolution, features):
        super().__init__()
        c1, c2, c3 = channels
        self.convs = nn.Sequential(
            nn.Conv2d(4, c1, 8, 4), nn.ReLU(), nn.Conv2d(c1, c2, 4, 2), nn.ReLU(), nn.Conv2d(c2, c3, 3, 1), nn.ReLU()
        )
        side = resolution
        for k, s in ((8, 4), (4, 2), (3, 1)):
            side = (side - k) // s + 1
        self.fc = nn.Linear(c3 * side * side, features)

    def forward(self, x):
        return torch.relu(self.fc(self.convs(x).flatten(1)))


class RewardTower(Tower):
    """ω_g: the same 3-convolution tower over one goal frame."""

    def __init__(self, channels, resolution, features):
        super().__init__(channels, resolution, features)
        c1 = channels[0]
        self.convs[0] = nn.Conv2d(1, c1, 8, 4)

    def forward(self, x):
        return self.fc(self.convs(x).flatten(1))


class ActorCritic(nn.Module):
    def __init__(self, channels, resolution, d, fusion, hidden):
        super().__init__()
        self.siamese = Tower(channels, resolution, d)
        self.trunk = nn.Sequential(
            nn.Linear(2 * d, fusion), nn.ReLU(), nn.Linear(fusion, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU()
        )
        self.policy = nn.Linear(hidden, 4)
        self.value = nn.Sequential(nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, 1))
        self.psi = nn.Sequential(nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, d))

    def heads(self, s, g):
        x = self.trunk(torch.cat([s, g], 1))
        return self.policy(x), self.value(x).squeeze(-1), self.psi(x), x


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--resolution", type=int, default=110)
    p.add_argument("--agents", type=int, default=32)
    p.add_argument("--t-max", type=int, default=20)
    p.add_argument("--epochs", type=int, default=4)
    p.add_argument("--minibatches", type=int, default=4)
    p.add_argument("--updates", type=int, default=4)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--goals", type=int, default=5)
    p.add_argument("--channels", default="32,64,64", help="the three convolutions' channels")
    p.add_argument("--feature-dim", type=int, default=512)
    p.add_argument("--fusion-dim", type=int, default=1024)
    p.add_argument("--hidden-dim", type=int, default=512)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    r, m, t = a.resolution, a.agents, a.t_max
    channels = tuple(int(c) for c in a.channels.split(","))
    d, hidden = a.feature_dim, a.hidden_dim
    net = ActorCritic(channels, r, d, a.fusion_dim, hidden)
    encoder = Tower(channels, r, d)
    reward = RewardTower(channels, r, d)
    pose_absolute = nn.Linear(d, 4)
    pose_relative = nn.Linear(hidden, 4)
    opt = torch.optim.RMSprop(net.parameters(), lr=7e-4, alpha=0.99, eps=1e-5)
    pose_opt = torch.optim.RMSprop(
        list(pose_absolute.parameters()) + list(pose_relative.parameters()), lr=7e-4, alpha=0.99, eps=1e-5
    )
    reward_opt = torch.optim.RMSprop(reward.parameters(), lr=7e-4, alpha=0.99, eps=1e-5)
    frames = torch.randint(0, 255, (180, r, r), dtype=torch.uint8)
    goals = torch.randint(0, 180, (a.goals,))
    batch = m * t

    def update():
        with torch.no_grad():
            g = net.siamese(frames[goals].float().div(255).unsqueeze(1).expand(-1, 4, -1, -1))
            ga = g[torch.arange(m) % a.goals]
            stacks = []
            for _ in range(t):
                idx = torch.randint(0, 180, (m, 4))
                s = net.siamese(frames[idx].float().div(255))
                logits, _, _, _ = net.heads(s, ga)
                torch.multinomial(logits.softmax(-1), 1)
                stacks.append(idx)
            stacks = torch.cat(stacks)
            next_stacks = stacks.roll(1, 0)
            phi_next = nn.functional.normalize(encoder(frames[next_stacks].float().div(255)), dim=1)
        actions = torch.randint(0, 4, (batch,))
        adv = torch.randn(batch)
        ret = torch.randn(batch)
        psi_t = torch.randn(batch, d)
        slots = torch.arange(batch) % a.goals
        pose_t = torch.randn(batch, 4)
        goal_pose_t = torch.randn(a.goals, 4)
        for _ in range(a.epochs):
            order = torch.randperm(batch)
            for k in range(a.minibatches):
                i = order[k * batch // a.minibatches:(k + 1) * batch // a.minibatches]
                g = net.siamese(frames[goals].float().div(255).unsqueeze(1).expand(-1, 4, -1, -1))
                s = net.siamese(frames[stacks[i]].float().div(255))
                logits, v, psi, shared = net.heads(s, g[slots[i]])
                logp = logits.log_softmax(-1)
                loss = -(logp.gather(1, actions[i, None]).squeeze(1) * adv[i]).mean() + 0.5 * (v - ret[i]).pow(2).mean() \
                    + 0.1 * (psi - psi_t[i]).pow(2).mean() - 0.01 * -(logp.exp() * logp).sum(-1).mean()
                loss = loss + 3.0 * ((pose_absolute(s) - pose_t[i]).pow(2).mean()
                                     + (pose_absolute(g) - goal_pose_t).pow(2).mean()) \
                    + 3.0 * (pose_relative(shared) - pose_t[i]).pow(2).mean()
                opt.zero_grad()
                pose_opt.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(net.parameters(), 40.0)
                opt.step()
                nn.utils.clip_grad_norm_(list(pose_absolute.parameters()) + list(pose_relative.parameters()), 40.0)
                pose_opt.step()
        omega = reward(frames[goals].float().div(255).unsqueeze(1))[slots]
        reward_loss = (ret - (phi_next * omega).sum(-1)).pow(2).mean()
        reward_opt.zero_grad()
        reward_loss.backward()
        nn.utils.clip_grad_norm_(reward.parameters(), 40.0)
        reward_opt.step()

    update()
    start = time.perf_counter()
    for _ in range(a.updates):
        update()
    elapsed = time.perf_counter() - start
    print(f"pytorch training step: {batch * a.updates / elapsed:.0f} frames/s "
          f"(resolution {r}, {m} agents, t_max {t}, {a.goals} goals, {a.epochs}×{a.minibatches} passes, "
          f"channels {channels}, φ {d}, FC {a.fusion_dim}/{hidden}, {a.threads} threads)")


if __name__ == "__main__":
    main()
