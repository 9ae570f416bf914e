# docs and implementation details: docs/husd.md
"""HUSD (Hilbert Unsupervised Skill Discovery) on DDPG: pretraining with the intrinsic reward
r = r_entropy + lambda * r_mmd, finetuning with skill selection, evaluation. One self-contained file.

Where HUSD lives (the rest is CIC's script: `diff cic_ddpg.py husd_ddpg.py` shows HUSD's lines and little else):
- `Agent.intrinsic_reward`: r = r_entropy + lambda * r_mmd, the default MMD path first, the ablations after it;
- `mmd.skill_mmd_reward` (mmd.py:304-344): the per-sample MMD reward, with its plain-loop form (the paper's
  estimator; `mmd.skill_hsic_reward`, mmd.py:347-388, is `--mmd-estimator hsic`);
  `mmd.particle_entropy_reward` (mmd.py:429-456): CIC's entropy term r_entropy;
- `Args` under "HUSD's disentanglement reward", `raw_skill_scale` and `resolve_algorithm`: its flags and checks.

Read top to bottom: `DEFAULTS` (the defaults that depend on the setting) and Args, the networks, the agent (this
algorithm's steps first, then URLB's DDPG update), replay and skills, the loop (`main`, its end `finish_run`),
evaluation. Below the PLUMBING line (flag checks, run folders, snapshots and checkpoints, logging, errors) nothing
is about the algorithm: a reader may stop there.
"""

from __future__ import annotations

import csv
import json
import math
import os
import platform
import random
import re
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import tyro
from tqdm import tqdm

import maze_env
import mmd

SNAPSHOT_FORMAT = 1
# flags that may change between a run and its --resume (they do not change what is computed)
RUN_CONTROL_FLAGS = {"resume", "checkpoint_every", "progress", "threads", "track", "wandb_project_name",
                     "wandb_entity", "capture_video", "cuda", "run_dir"}
ARCHITECTURE = ("hidden_dim", "skill_dim", "skill_type")
"""flags a finetuning run takes from its snapshot (the shapes of the networks)"""
LOG_EVERY = 1000
"""updates between two logs of the losses and rewards (their means over these updates)"""
SETTING_FLAGS = {"eval_every_frames": "URLB", "num_eval_episodes": "URLB", "capture_video": "URLB",
                 "expert_table": "URLB", "num_eval_trajectories": "maze"}
"""flags read in one setting only: given away from their default in the other, they would be ignored"""
DEFAULTS: dict[str, dict[str, int | float | str]] = {
    "num_train_frames": {"maze": 125_000, "URLB": 2_000_000, "finetuning": 100_000},  # maze: 2,500 episodes x 50
    "batch_size": {"maze": 128, "URLB": 1024},
    "hidden_dim": {"maze": 128, "URLB": 1024},
    "skill_type": {"maze": "onehot", "URLB": "uniform"},
    "skill_dim": {"onehot": 10, "uniform": 64},
    "mmd_lambda": {"maze": 15.0, "URLB": "from URLB_LAMBDA"},
}
"""The defaults that depend on the setting, {flag: {setting: value}}: what `resolve` gives a flag left at None (or
at auto), by environment (the maze's, URLB's; finetuning's where it differs) or by the flag its docstring names. A
finetuning run takes the ARCHITECTURE flags from its snapshot instead."""


def by_setting(flag: str) -> object:
    """--help's "(default: ...)" of a flag whose default depends on the setting: its row of DEFAULTS."""
    row = "; ".join(f"{setting} {value}" for setting, value in DEFAULTS[flag].items())
    also = "; finetuning a snapshot: its own" if flag in ARCHITECTURE else ""
    return tyro.conf.arg(help_behavior_hint=lambda label: f"(default: {label} = {row}{also})")


@dataclass
class Args:
    exp_name: str = os.path.basename(__file__)[: -len(".py")]
    """the name of this experiment (also the algorithm tag stored in snapshots)"""
    env_id: str = "square_a"
    """a maze layout (square_a, square_tree, ...), a URLB domain (walker, quadruped, jaco: pretraining)
    or a URLB task (walker_run, ...: finetuning)"""
    seed: int = 1
    """seed of the experiment"""
    mode: Literal["pretrain", "finetune"] = "pretrain"
    """pretrain with the intrinsic reward, or finetune a snapshot on a task's extrinsic reward"""
    torch_deterministic: bool = True
    """if toggled, `torch.backends.cudnn.deterministic=True`"""
    cuda: bool = True
    """if toggled, cuda will be used when available"""
    threads: int = 0
    """torch CPU threads (0: one on the maze, whose small networks gain nothing from more and slow down
    badly when threads outnumber free cores; torch's default on URLB)"""
    track: bool = False
    """if toggled, this experiment will be tracked with Weights and Biases"""
    wandb_project_name: str = "husd"
    """the wandb's project name"""
    wandb_entity: str | None = None
    """the entity (team) of wandb's project"""
    capture_video: bool = False
    """record videos of the evaluation episodes (URLB only) into the run folder"""
    run_dir: str | None = None
    """the run folder (None: runs/<env_id>__<exp_name>__<seed>__<mode>)"""
    resume: bool = False
    """continue the run in the run folder from its checkpoint.pt (a folder without one, or none: the run starts
    from frame 0, saying so; a finished run: nothing to do, and changed flags are refused as for an unfinished one)"""
    checkpoint_every: int = 0
    """write checkpoint.pt every this many frames, at the next episode end (0: only when the run ends)"""
    snapshot_path: str | None = None
    """the pretraining snapshot to finetune (finetune mode)"""
    from_scratch: bool = False
    """finetune without a snapshot: the from-scratch control (URLB's `ddpg` row, exp_name "ddpg"): the same
    DDPG, networks and finetuning loop from a fresh initialisation, no skill input, random actions for the
    first num_seed_frames"""
    progress: bool = True
    """show a tqdm progress bar"""

    # Schedule (URLB's names)
    num_train_frames: Annotated[int | None, by_setting("num_train_frames")] = None
    """frames to run"""
    num_seed_frames: int = 4000
    """frames before the first update, of uniformly random actions (pretraining; finetuning without a skill sweep);
    finetuning's skill sweep acts with the policy and lasts num_sweep_skills x sweep_steps_per_skill frames"""
    eval_every_frames: int = 10000
    """evaluate every this many frames (URLB)"""
    num_eval_episodes: int = 10
    """deterministic evaluation episodes per evaluation"""
    snapshot_frames: tuple[int, ...] = (100_000, 500_000, 1_000_000, 2_000_000)
    """frames at which pretraining writes snapshot_<frames>.pt (URLB); the last frame always writes one"""

    # DDPG (URLB)
    batch_size: Annotated[int | None, by_setting("batch_size")] = None
    """mini-batch size"""
    hidden_dim: Annotated[int | None, by_setting("hidden_dim")] = None
    """hidden width of the actor, the critic and the CIC networks"""
    lr: float = 1e-4
    """Adam learning rate of every network"""
    nstep: int = 3
    """n-step returns"""
    gamma: float = 0.99
    """discount"""
    critic_target_tau: float = 0.01
    """Polyak rate of the target critic"""
    update_every_steps: int = 2
    """one agent update every this many environment steps"""
    stddev: float = 0.2
    """exploration noise standard deviation (fixed)"""
    stddev_clip: float = 0.3
    """noise clip for the target action and the actor loss"""
    buffer_size: int = 1_000_000
    """replay capacity in transitions"""

    # Skills
    skill_dim: Annotated[int | None, by_setting("skill_dim")] = None
    """skill dimension (its default by --skill-type)"""
    skill_type: Annotated[Literal["auto", "uniform", "onehot", "none"], by_setting("skill_type")] = "auto"
    """uniform: z ~ U[0,1]^skill_dim; onehot: one of skill_dim one-hot skills; auto: by environment; none: no skills,
    the from-scratch control's (--from-scratch sets it; refused without)"""
    update_skill_every_step: int = 50
    """resample the skill every this many steps and at every reset (one skill per 50-step maze episode)"""

    # CIC representation and entropy reward
    cpc_temperature: float = 0.5
    """temperature of the InfoNCE (CPC) loss"""
    knn_k: int = 16
    """neighbours of the particle entropy estimate"""
    knn_clip: float = 5e-4
    """subtracted from the normalised kNN distances before flooring at 0"""
    knn_rms: bool = True
    """divide the kNN distances by their running variance (CIC)"""

    # HUSD's disentanglement reward
    mmd_lambda: Annotated[float | None, by_setting("mmd_lambda")] = None
    """weight lambda of the MMD reward (URLB_LAMBDA: the pilots' choice per domain and --mmd-estimator, required
    where there is none; the paper's values lie in [1e2, 1e4]; why: docs/urlb.md, "HUSD's lambda on URLB")"""
    intrinsic_reward_scale: float = 1.0
    """multiplies the whole pretraining reward r_entropy + lambda * r_mmd: the same objective, on another scale
    for the critic (1 = the paper's; the maze study's rescaled lambda runs use 15 / lambda)"""
    mmd_bandwidths: tuple[float, ...] = (0.1, 0.325, 0.55, 0.775, 1.0)
    """Gaussian bandwidths (paper Table 3: 5 in [0.1, 1], uniform weights)"""
    mmd_r: int = 250
    """diagonals R of the incomplete design (paper: 250; capped at batch_size // 2 - 1)"""
    mmd_space: Literal["state", "key", "raw"] = "state"
    """transition embedding in the MMD: state = normalised g(s'); key = normalised CPC key
    pred_net(g(s), g(s')); raw = the observation s'"""
    mmd_skill_space: Literal["raw", "embedding"] = "raw"
    """skill side of the MMD: raw = the skill itself (scaled so independent skills are sqrt(2) apart);
    embedding = the normalised CPC query skill_net(z)"""
    mmd_estimator: Literal["incomplete", "hsic"] = "incomplete"
    """estimator of MMD^2(p(s, z), p(s) p(z)): incomplete = the paper's incomplete U-statistic, each sample paired
    with the skill z' of an independent draw (mmd.skill_mmd_reward); hsic = the product of marginals taken over the
    whole batch, no z' draw (mmd.skill_hsic_reward; docs/husd.md)"""

    # Finetuning
    num_sweep_skills: int = 80
    """continuous skills: values c * ones, c in linspace(0, 1, num_sweep_skills), tried first (one-hot
    skills: each of them)"""
    sweep_steps_per_skill: int = 50
    """steps per swept skill"""
    expert_table: Literal["husd", "urlb"] = "husd"
    """expert scores that normalise finetuning returns (HUSD paper Table 4, or URLB's table)"""

    # Maze outputs
    num_eval_trajectories: int = 20
    """trajectories per skill sampled at the end of a maze run (with the exploration noise)"""

    # Filled in by `resolve`
    run_name: str = field(default="", init=False)
    is_maze: bool = field(default=False, init=False)


# ---------------------------------------------------------------------------------------------
# Networks: URLB's DDPG for states
# ---------------------------------------------------------------------------------------------
def weight_init(m: nn.Module) -> None:
    if isinstance(m, nn.Linear):
        nn.init.orthogonal_(m.weight.data)
        nn.init.zeros_(m.bias)


def mlp(inp: int, hidden: int, out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(inp, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                         nn.Linear(hidden, out))


class Actor(nn.Module):
    def __init__(self, inp: int, act_dim: int, hidden: int):
        super().__init__()
        self.trunk = nn.Sequential(nn.Linear(inp, hidden), nn.LayerNorm(hidden), nn.Tanh())
        self.policy = nn.Sequential(nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, act_dim))
        self.apply(weight_init)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.policy(self.trunk(x)))


class Critic(nn.Module):
    def __init__(self, inp: int, act_dim: int, hidden: int):
        super().__init__()
        self.trunk = nn.Sequential(nn.Linear(inp + act_dim, hidden), nn.LayerNorm(hidden), nn.Tanh())
        self.q1 = nn.Sequential(nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, 1))
        self.q2 = nn.Sequential(nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, 1))
        self.apply(weight_init)

    def forward(self, x: torch.Tensor, a: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.trunk(torch.cat([x, a], dim=-1))
        return self.q1(h), self.q2(h)


def explore(mu: torch.Tensor, std: float, gen: torch.Generator, clip: float | None = None) -> torch.Tensor:
    """mu + N(0, std^2) noise (clipped to +-clip when given), clamped to [-1 + 1e-6, 1 - 1e-6] straight-through,
    as URLB's TruncatedNormal: the value is clamped, the gradient passes as if it were not, so a sample pushed
    past the bound still tells the actor which way to move."""
    noise = torch.randn(mu.shape, generator=gen, device=mu.device) * std
    if clip is not None:
        noise = noise.clamp(-clip, clip)
    x = mu + noise
    return x - x.detach() + x.detach().clamp(-1.0 + 1e-6, 1.0 - 1e-6)


# ---------------------------------------------------------------------------------------------
# Networks: CIC's representation
# ---------------------------------------------------------------------------------------------
class CIC(nn.Module):
    """g = state_net (obs -> skill_dim), skill_net (query), pred_net (key from g(s), g(s'))."""

    def __init__(self, obs_dim: int, skill_dim: int, hidden: int):
        super().__init__()
        self.state_net = mlp(obs_dim, hidden, skill_dim)
        self.skill_net = mlp(skill_dim, hidden, skill_dim)
        self.pred_net = mlp(2 * skill_dim, hidden, skill_dim)
        self.apply(weight_init)

    def forward(self, obs, next_obs, skill):
        """CPC query skill_net(z) and key pred_net(g(s), g(s'))."""
        key = self.pred_net(torch.cat([self.state_net(obs), self.state_net(next_obs)], 1))
        return self.skill_net(skill), key


def cpc_loss(query: torch.Tensor, key: torch.Tensor, temperature: float) -> torch.Tensor:
    """InfoNCE over the batch: each skill's query must pick its own transition's key."""
    logits = F.normalize(query, dim=1) @ F.normalize(key, dim=1).T / temperature  # (B, B)
    return F.cross_entropy(logits, torch.arange(len(logits), device=logits.device))


# ---------------------------------------------------------------------------------------------
# The agent: the CIC representation step and HUSD's reward, then URLB's DDPG update
# ---------------------------------------------------------------------------------------------
class Agent:
    """URLB's DDPG agent for states with CIC's representation and HUSD's reward. `update` runs, on a replay
    batch, the representation step, the intrinsic reward, the critic step, the actor step and the target update."""

    def __init__(self, args: Args, obs_dim: int, act_dim: int, device: torch.device):
        self.args, self.device = args, device
        inp = obs_dim + args.skill_dim
        self.actor = Actor(inp, act_dim, args.hidden_dim).to(device)
        self.critic = Critic(inp, act_dim, args.hidden_dim).to(device)
        self.critic_target = Critic(inp, act_dim, args.hidden_dim).to(device)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.cic = CIC(obs_dim, args.skill_dim or 1, args.hidden_dim).to(device)  # (the control: unused, width 1)
        self.rms = mmd.RunningMeanStd().to(device)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=args.lr, fused=True)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=args.lr, fused=True)
        self.cic_opt = torch.optim.Adam(self.cic.parameters(), lr=args.lr, fused=True)
        self.bandwidths = torch.tensor(args.mmd_bandwidths, dtype=torch.float32, device=device)
        self.mmd_r = min(args.mmd_r, args.batch_size // 2 - 1)
        self.skill_scale = raw_skill_scale(args)

    def update_representation(self, b: dict[str, torch.Tensor]) -> torch.Tensor:
        query, key = self.cic(b["obs"], b["next_obs"], b["skill"])
        loss = cpc_loss(query, key, self.args.cpc_temperature)
        self.cic_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.cic_opt.step()
        return loss.detach()

    @torch.no_grad()
    def intrinsic_reward(self, b: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """(B, 1) r = scale * (r_entropy + lambda * r_mmd) (with the just-updated representation), and metrics."""
        a = self.args
        gn = self.cic.state_net(b["next_obs"])  # g(s'), s' = the n-step next observation
        r_ent = mmd.particle_entropy_reward(gn, gn, a.knn_k, self.rms if a.knn_rms else None, a.knn_clip)
        if a.mmd_lambda == 0:  # CIC, bit for bit
            r_mmd = torch.zeros_like(r_ent)
        else:
            # the default: MMD^2 between (g(s'), z) and (g(s'), z'), z' the skill of an independent draw of rows;
            # g(s') normalised, the skills scaled so that two independent ones are sqrt(2) apart
            feat = F.normalize(gn, dim=1)
            z, zp = b["skill"] * self.skill_scale, b["indep_skill"] * self.skill_scale
            # the ablations: another transition side (--mmd-space) or skill side (--mmd-skill-space)
            if a.mmd_space == "key":
                feat = F.normalize(self.cic.pred_net(torch.cat([self.cic.state_net(b["obs"]), gn], 1)), dim=1)
            elif a.mmd_space == "raw":
                feat = b["next_obs"]
            if a.mmd_skill_space == "embedding":
                z, zp = (F.normalize(self.cic.skill_net(b[k]), dim=1) for k in ("skill", "indep_skill"))
            if a.mmd_estimator == "hsic":  # the batch's own product of marginals: z' is not used
                r_mmd = mmd.skill_hsic_reward(feat, z, self.bandwidths)
            else:
                r_mmd = mmd.skill_mmd_reward(feat, z, zp, self.bandwidths, self.mmd_r)
        metrics = {"charts/r_entropy": r_ent.mean(), "charts/r_mmd": r_mmd.mean(),
                   # what the policy feels is the within-batch spread of each term (before --intrinsic-reward-scale)
                   "charts/r_entropy_std": r_ent.std(), "charts/lambda_r_mmd_std": a.mmd_lambda * r_mmd.std()}
        return (a.intrinsic_reward_scale * (r_ent + a.mmd_lambda * r_mmd)).unsqueeze(1), metrics

    def representation_and_reward(self, rb: ReplayBuffer, rng: np.random.Generator) -> tuple[dict, torch.Tensor, dict]:
        """The pretraining part of an update: a replay batch, one CPC step on it, then the reward with the updated
        representation. Returns (batch, (B, 1) reward, metrics)."""
        b = to_torch(rb.sample(self.args.batch_size, rng), self.device)
        m = {"losses/cpc_loss": self.update_representation(b)}
        reward, reward_metrics = self.intrinsic_reward(b)
        return b, reward, {**m, **reward_metrics}

    @torch.no_grad()
    def act(self, obs: np.ndarray, skill: np.ndarray, gen: torch.Generator, explore_: bool) -> np.ndarray:
        x = torch.as_tensor(np.concatenate([obs, skill], -1), device=self.device).unsqueeze(0)
        mu = self.actor(x)
        return (explore(mu, self.args.stddev, gen) if explore_ else mu)[0].cpu().numpy()

    def update_critic(self, x, action, reward, discount, next_x, gen) -> tuple[torch.Tensor, torch.Tensor]:
        with torch.no_grad():
            next_action = explore(self.actor(next_x), self.args.stddev, gen, self.args.stddev_clip)
            target_q = reward + discount * torch.min(*self.critic_target(next_x, next_action))
        q1, q2 = self.critic(x, action)
        loss = F.mse_loss(q1, target_q) + F.mse_loss(q2, target_q)
        self.critic_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.critic_opt.step()
        return loss.detach(), q1.detach().mean()

    def update_actor(self, x, gen) -> torch.Tensor:
        action = explore(self.actor(x), self.args.stddev, gen, self.args.stddev_clip)
        self.critic.requires_grad_(False)  # gradients flow through the critic to the action only
        loss = -torch.min(*self.critic(x, action)).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.critic.requires_grad_(True)
        self.actor_opt.step()
        return loss.detach()

    def update(self, rb: ReplayBuffer, rng: np.random.Generator, gen: torch.Generator,
               intrinsic: bool) -> dict[str, torch.Tensor]:
        """One agent update: in pretraining `representation_and_reward`, in finetuning a batch and its task reward;
        then the critic, the actor and the target. Returns detached metrics (tensors: no host sync)."""
        if intrinsic:
            b, reward, m = self.representation_and_reward(rb, rng)
        else:
            b = to_torch(rb.sample(self.args.batch_size, rng), self.device)
            reward, m = b["reward"], {}
        m["charts/batch_reward"] = reward.mean()
        x = torch.cat([b["obs"], b["skill"]], 1)
        next_x = torch.cat([b["next_obs"], b["skill"]], 1)
        m["losses/critic_loss"], m["losses/q_values"] = self.update_critic(x, b["action"], reward, b["discount"],
                                                                          next_x, gen)
        m["losses/actor_loss"] = self.update_actor(x, gen)
        with torch.no_grad():
            for p, pt in zip(self.critic.parameters(), self.critic_target.parameters(), strict=True):
                pt.lerp_(p, self.args.critic_target_tau)
        return m

    def modules(self) -> dict[str, nn.Module | torch.optim.Optimizer]:
        """Everything with a state: what a checkpoint saves."""
        return {"actor": self.actor, "critic": self.critic, "critic_target": self.critic_target, "cic": self.cic,
                "rms": self.rms, "actor_opt": self.actor_opt, "critic_opt": self.critic_opt, "cic_opt": self.cic_opt}

    def pretrained(self) -> dict[str, dict]:
        """What a snapshot keeps: the actor, the critic and the representation."""
        return {"actor": self.actor.state_dict(), "critic": self.critic.state_dict(), "cic": self.cic.state_dict(),
                "rms": self.rms.state_dict()}


# ---------------------------------------------------------------------------------------------
# Replay: in-RAM numpy, n-step transitions sampled inside episodes
# ---------------------------------------------------------------------------------------------
class ReplayBuffer:
    """Rows are time steps: row j holds obs_j, the action a_j taken there, the reward r_j received and
    the skill z_j. An episode of T steps writes T + 1 rows (the last one holds the final observation and
    no action). Row i starts a valid n-step sample once row i + n of the same episode is written."""

    def __init__(self, capacity: int, obs_dim: int, act_dim: int, skill_dim: int, nstep: int, gamma: float):
        self.capacity, self.nstep, self.gamma = capacity, nstep, gamma
        self.obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.action = np.zeros((capacity, act_dim), dtype=np.float32)
        self.reward = np.zeros(capacity, dtype=np.float32)
        self.skill = np.zeros((capacity, skill_dim), dtype=np.float32)
        self.valid = np.zeros(capacity, dtype=bool)
        self.t_in_episode = np.zeros(capacity, dtype=np.int64)
        self.ptr = 0
        self.size = 0
        self._t = 0
        self._n_valid = 0  # = valid[:size].sum(), kept up to date (summing 1e6 flags every step is slow)

    def add(self, obs: np.ndarray, action: np.ndarray | None, reward: float, skill: np.ndarray, first: bool) -> None:
        """Write one row; `action is None` for the final observation of an episode."""
        j = self.ptr
        if first:
            self._t = 0
        self.obs[j], self.skill[j], self.reward[j] = obs, skill, reward
        self.action[j] = 0.0 if action is None else action
        self._n_valid -= int(self.valid[j])
        self.valid[j] = False
        self.t_in_episode[j] = self._t
        if self._t >= self.nstep:
            start = (j - self.nstep) % self.capacity
            self._n_valid += int(not self.valid[start])
            self.valid[start] = True
        self._t += 1
        self.ptr = (j + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def num_valid(self) -> int:
        return self._n_valid

    def _indices(self, n: int, rng: np.random.Generator) -> np.ndarray:
        idx = rng.integers(0, self.size, size=n)
        bad = ~self.valid[idx]
        while bad.any():  # rejection: valid rows are the vast majority (all but n + 1 per episode)
            idx[bad] = rng.integers(0, self.size, size=int(bad.sum()))
            bad = ~self.valid[idx]
        return idx

    def sample(self, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """n transitions (obs, action, n-step reward, discount, next_obs = obs n steps later, skill) and
        `indep_skill`: skills of a second, independent draw of rows (the MMD's marginal samples)."""
        if self.num_valid() == 0:
            raise ValueError("the replay buffer holds no complete n-step transition yet")
        idx = self._indices(n, rng)
        steps = (idx[:, None] + np.arange(self.nstep)) % self.capacity  # (n, nstep)
        reward = (self.reward[steps] * self.gamma ** np.arange(self.nstep)).sum(1, dtype=np.float32)
        return {"obs": self.obs[idx], "action": self.action[idx], "reward": reward[:, None],
                "discount": np.full((n, 1), self.gamma**self.nstep, dtype=np.float32),
                "next_obs": self.obs[(idx + self.nstep) % self.capacity], "skill": self.skill[idx],
                # HUSD's independent skills; every script draws them, so that all five consume the same
                # random stream (husd_ddpg.py --mmd-lambda 0 is cic_ddpg.py bit for bit)
                "indep_skill": self.skill[self._indices(n, rng)]}

    def state_dict(self) -> dict:
        n = self.size
        return {"obs": self.obs[:n].copy(), "action": self.action[:n].copy(), "reward": self.reward[:n].copy(),
                "skill": self.skill[:n].copy(), "valid": self.valid[:n].copy(), "t": self.t_in_episode[:n].copy(),
                "ptr": self.ptr, "size": self.size, "_t": self._t}

    def load_state_dict(self, d: dict) -> None:
        n = d["size"]
        self.obs[:n], self.action[:n], self.reward[:n] = d["obs"], d["action"], d["reward"]
        self.skill[:n], self.valid[:n], self.t_in_episode[:n] = d["skill"], d["valid"], d["t"]
        self.ptr, self.size, self._t = d["ptr"], n, d["_t"]
        self._n_valid = int(self.valid[:n].sum())


def to_torch(batch: dict[str, np.ndarray], device: torch.device) -> dict[str, torch.Tensor]:
    return {k: torch.as_tensor(v, device=device) for k, v in batch.items()}


# ---------------------------------------------------------------------------------------------
# Skills
# ---------------------------------------------------------------------------------------------
def sample_skill(args: Args, rng: np.random.Generator) -> np.ndarray:
    if args.skill_type == "none":  # the from-scratch control: an empty vector (draws nothing from `rng`)
        return np.zeros(0, dtype=np.float32)
    if args.skill_type == "onehot":
        return np.eye(args.skill_dim, dtype=np.float32)[rng.integers(args.skill_dim)]
    return rng.uniform(0.0, 1.0, size=args.skill_dim).astype(np.float32)


def sweep_skills(args: Args) -> np.ndarray:
    """(S, skill_dim) skills tried one after the other at the start of finetuning (HUSD paper): c * ones
    for c in linspace(0, 1, num_sweep_skills); for one-hot skills, each of them."""
    if args.skill_type == "none":  # the from-scratch control: no sweep, random actions first
        return np.zeros((0, 0), dtype=np.float32)
    if args.skill_type == "onehot":
        return np.eye(args.skill_dim, dtype=np.float32)
    return np.linspace(0.0, 1.0, args.num_sweep_skills, dtype=np.float32)[:, None] * np.ones(args.skill_dim, np.float32)


def skill_for_step(args: Args, rng: np.random.Generator, skill: np.ndarray, t: int, episode_steps: int) -> np.ndarray:
    """Pretraining's skill at step t of an episode: a new one at its start and every update_skill_every_step steps."""
    return sample_skill(args, rng) if t % args.update_skill_every_step == 0 else skill



def raw_skill_scale(args: Args) -> float:
    """Scale so that two independent skills are sqrt(2) apart on average in squared distance, like
    orthogonal unit vectors: 1 for one-hot skills, sqrt(12 / d) for U[0,1]^d (E||z - z'||^2 = d / 6)."""
    return math.sqrt(12.0 / args.skill_dim) if args.skill_type == "uniform" else 1.0


# ---------------------------------------------------------------------------------------------
# The loop
# ---------------------------------------------------------------------------------------------
def main(args: Args) -> dict:
    """One pretraining or finetuning run, from the start or (--resume) from its checkpoint; returns done.json."""
    args, snapshot = resolve(args)
    run_dir = Path(args.run_dir) if args.run_dir else Path("runs") / args.run_name
    if args.resume and (run_dir / "done.json").exists():  # complete: nothing to do, if the flags agree
        return finished_run(args, run_dir)
    checkpoint = open_run_dir(args, run_dir)  # what a --resume continues from, or None

    device = seed_everything(args)
    env = make_env(args, args.seed)
    eval_env = None if args.is_maze else make_env(args, args.seed + 10_000,
                                                  video_dir=run_dir / "videos" if args.capture_video else None)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    agent = Agent(args, obs_dim, act_dim, device)
    if snapshot is not None:
        load_pretrained(agent, snapshot, args, obs_dim, act_dim)
    rb = ReplayBuffer(replay_capacity(args), obs_dim, act_dim, args.skill_dim, args.nstep, args.gamma)
    candidates = sweep_skills(args) if args.mode == "finetune" else np.zeros((0, args.skill_dim), np.float32)
    loop = LoopState.start(args, device, len(candidates))  # counters, random streams, sweep scores
    if checkpoint is not None:
        restore_checkpoint(checkpoint, agent, rb, loop, env, eval_env)
    log = RunLog(args, run_dir, device, resumed_at=None if checkpoint is None else loop.step)

    intrinsic = args.mode == "pretrain"
    sweep_len = len(candidates) * args.sweep_steps_per_skill
    episode_steps = env.unwrapped.max_episode_steps
    bar = tqdm(total=args.num_train_frames, initial=loop.step, disable=not args.progress, desc=args.run_name,
               dynamic_ncols=True)
    start_time, start_step = time.time(), loop.step
    obs, _ = env.reset(seed=args.seed if checkpoint is None else None)
    skill = np.zeros(args.skill_dim, dtype=np.float32)  # set at the first step
    ep_return, ep_len, first = 0.0, 0, True
    while loop.step < args.num_train_frames:
        # skill: pretraining draws them; finetuning tries the candidates one after the other, then keeps the best
        if args.mode == "pretrain":
            skill = skill_for_step(args, loop.rng, skill, ep_len, episode_steps)
        elif loop.step < sweep_len:
            skill = candidates[loop.step // args.sweep_steps_per_skill]
        elif loop.chosen_skill is None and len(candidates) > 0:
            choose_skill(candidates, loop, log, bar)
        if loop.chosen_skill is not None:
            skill = loop.chosen_skill

        # act: uniformly random while seeding (pretraining, finetuning without a sweep), otherwise the policy
        if loop.step < args.num_seed_frames and (args.mode == "pretrain" or sweep_len == 0):
            action = loop.rng.uniform(-1.0, 1.0, size=act_dim).astype(np.float32)
        else:
            action = agent.act(obs, skill, loop.gen, explore_=True)
        next_obs, reward, term, trunc, _ = env.step(action)
        rb.add(obs, action, float(reward), skill, first)
        if loop.step < sweep_len:
            loop.sweep_scores[loop.step // args.sweep_steps_per_skill] += float(reward) / args.sweep_steps_per_skill
        obs, ep_return, ep_len, first = next_obs, ep_return + float(reward), ep_len + 1, False
        loop.step += 1
        bar.update(1)

        # update: one every update_every_steps steps after seeding; metrics summed on the device, logged as means
        if loop.step >= args.num_seed_frames and loop.step % args.update_every_steps == 0 and rb.num_valid() > 0:
            for k, v in agent.update(rb, loop.rng, loop.gen, intrinsic).items():
                loop.sums[k] = loop.sums[k] + v if k in loop.sums else v.clone()
            loop.n_updates += 1
            if loop.n_updates % LOG_EVERY == 0:
                check_finite(loop.sums, loop.step)
                for k, v in loop.sums.items():
                    log.scalar(k, float(v) / LOG_EVERY, loop.step)
                loop.sums = {}
                log.scalar("charts/SPS", int((loop.step - start_step) / (time.time() - start_time)), loop.step)

        # evaluation and snapshots before a checkpoint of the same step, so that a resumed run never skips them
        if not args.is_maze and loop.step % args.eval_every_frames == 0:
            evaluate_and_log(agent, eval_env, args, loop, log, bar)
        if not args.is_maze and intrinsic and loop.step in args.snapshot_frames and loop.step < args.num_train_frames:
            save_snapshot(agent, args, obs_dim, act_dim, loop.step, run_dir)

        # episode end: the final observation closes the episode in the buffer; checkpoints fall here
        if term or trunc:
            rb.add(obs, None, 0.0, skill, False)
            log.scalar("charts/episodic_return", ep_return, loop.step)
            log.scalar("charts/episodic_length", ep_len, loop.step)
            loop.episode += 1
            checkpoint_if_due(run_dir, args, agent, rb, loop, env, eval_env, log, start_time)
            obs, _ = env.reset()
            ep_return, ep_len, first = 0.0, 0, True
    return finish_run(run_dir, args, agent, env, eval_env, loop, log, bar, start_time)


def choose_skill(candidates: np.ndarray, loop: LoopState, log: RunLog, bar: tqdm) -> None:
    """The end of the finetuning sweep: keep the candidate with the best mean reward per step."""
    best = int(np.argmax(loop.sweep_scores))
    loop.chosen_skill = candidates[best]
    for k, v in enumerate(loop.sweep_scores):
        log.scalar("charts/skill_sweep_reward", v, k)
    log.scalar("charts/chosen_skill_index", best, loop.step)
    bar.write(f"skill sweep: best of {len(candidates)} is #{best} (mean reward {loop.sweep_scores[best]:.4f})")


def finish_run(run_dir: Path, args: Args, agent: Agent, env, eval_env, loop: LoopState, log: RunLog, bar: tqdm,
               start_time: float) -> dict:
    """The end of a run: the last frame's evaluation (URLB), pretraining's final snapshot, the maze's trajectories
    and metrics, then done.json (the checkpoint goes: snapshots and the logs hold what is needed). Returns done.json;
    `start_time`: when this process's training began."""
    check_finite(loop.sums, loop.step)
    if not args.is_maze and loop.step % args.eval_every_frames != 0:  # the last frame's, counted in the timings
        evaluate_and_log(agent, eval_env, args, loop, log, bar)
    bar.close()

    # time_s: the whole run across resumes (None if an earlier process did not record its share)
    this_process = time.time() - start_time
    result: dict = {"frames": loop.step, "time_s": None if loop.elapsed_s is None else loop.elapsed_s + this_process,
                    "time_s_this_process": this_process, "eval_time_s": loop.eval_s, "cpu_info": cpu_info()}
    if args.mode == "pretrain":
        save_snapshot(agent, args, env.observation_space.shape[0], env.action_space.shape[0], loop.step, run_dir)
    if args.is_maze:
        result.update(maze_report(agent, args, run_dir))
        print(f"coverage (bins 0.5 / 0.1): {result['coverage_0.5']:.3f} / {result['coverage_0.1']:.3f}; skill accuracy "
              f"from final states {result['final_state_accuracy']:.3f}, from trajectories "
              f"{result['trajectory_accuracy']:.3f} (chance {result['chance']:.3f}); picture: {run_dir / 'skills.png'}")
    env.close()
    if eval_env is not None:
        eval_env.close()  # writes the video of the last evaluation episode
    log.close()
    atomic_write_json(run_dir / "done.json", result)
    (run_dir / "checkpoint.pt").unlink(missing_ok=True)  # complete: snapshots and the logs hold what is needed
    return result


# ---------------------------------------------------------------------------------------------
# Evaluation
# ---------------------------------------------------------------------------------------------
def evaluate_and_log(agent: Agent, env, args: Args, loop: LoopState, log: RunLog, bar: tqdm) -> None:
    """Evaluate at the loop's frame, with evaluation's own random streams (evaluating never changes training),
    and write the row of eval.csv."""
    t0 = time.time()

    def skill_fn():
        return loop.chosen_skill if loop.chosen_skill is not None else sample_skill(args, loop.rng_eval)

    ret = evaluate(agent, env, args, skill_fn, loop.gen_eval)
    score = ret / log.expert
    log.eval_row(loop.step, ret, score)
    bar.write(f"frame {loop.step}: eval return {ret:.1f} (normalised {score:.3f})")
    loop.eval_s = None if loop.eval_s is None else loop.eval_s + time.time() - t0


def evaluate(agent: Agent, env, args: Args, skill_fn, gen: torch.Generator) -> float:
    """Mean return of `num_eval_episodes` deterministic episodes; `skill_fn()` gives each episode's skill."""
    returns = []
    for _ in range(args.num_eval_episodes):
        obs, _ = env.reset()
        skill, done, ret = skill_fn(), False, 0.0
        while not done:
            obs, r, term, trunc, _ = env.step(agent.act(obs, skill, gen, explore_=False))
            ret += float(r)
            done = term or trunc
        returns.append(ret)
    return float(np.mean(returns))


@torch.no_grad()
def maze_rollouts(agent: Agent, args: Args, skills: np.ndarray, num: int, explore_: bool,
                  gen: torch.Generator) -> np.ndarray:
    """(K, num, T+1, 2) trajectories of each skill from the start, all K * num agents stepped at once."""
    env = maze_env.MazeEnv(args.env_id)
    K, T = len(skills), env.max_episode_steps
    pos = np.tile(env.layout.start, (K * num, 1))
    z = torch.as_tensor(np.repeat(skills, num, axis=0), device=agent.device)
    out = np.empty((K * num, T + 1, 2))
    out[:, 0] = pos
    for t in range(T):
        x = torch.cat([torch.as_tensor(pos, dtype=torch.float32, device=agent.device), z], 1)
        mu = agent.actor(x)
        a = explore(mu, args.stddev, gen) if explore_ else mu
        pos = maze_env.step_batch(env.layout, pos, a.cpu().numpy(), env.action_range)
        out[:, t + 1] = pos
    return out.reshape(K, num, T + 1, 2)


def maze_report(agent: Agent, args: Args, run_dir: Path) -> dict:
    """The end of a maze run: sampled and deterministic trajectories, the skills picture, the metrics."""
    gen = torch.Generator(device=agent.device).manual_seed(args.seed + 12345)
    if args.skill_type == "onehot":
        skills = np.eye(args.skill_dim, dtype=np.float32)
    else:
        skills = np.random.default_rng(args.seed + 12345).uniform(0, 1, (10, args.skill_dim)).astype(np.float32)
    sampled = maze_rollouts(agent, args, skills, args.num_eval_trajectories, True, gen)
    det = maze_rollouts(agent, args, skills, 1, False, gen)
    maze_env.save_trajectories(run_dir / "trajectories.npz", sampled, skills, positions_det=det, layout=args.env_id,
                               method=args.exp_name, seed=args.seed, frames=args.num_train_frames)
    disc = maze_env.skill_discriminability(sampled, skills, seed=args.seed)
    metrics = {"coverage_0.5": maze_env.coverage(sampled, args.env_id, 0.5),
               "coverage_0.1": maze_env.coverage(sampled, args.env_id, 0.1),
               "final_state_accuracy": disc["final_state_accuracy"],
               "trajectory_accuracy": disc["trajectory_accuracy"], "chance": disc["chance"]}
    title = (f"{args.exp_name} on {args.env_id}, seed {args.seed}: coverage {metrics['coverage_0.5']:.2f}, "
             f"accuracy {metrics['final_state_accuracy']:.2f}")
    maze_env.plot_trajectories(sampled, skills, args.env_id, run_dir / "skills.png", title=title)
    (run_dir / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    return metrics


# =============================================================================================
# PLUMBING: flag checks, run folders, snapshots and checkpoints, logging, errors. Nothing below is
# about the algorithm; a reader of the algorithm may stop here.
# =============================================================================================


# ---------------------------------------------------------------------------------------------
# Plumbing: flags
# ---------------------------------------------------------------------------------------------
def resolve(args: Args) -> tuple[Args, dict | None]:
    """Validate the flags, load the snapshot when finetuning (before anything is built) and fill the
    defaults that depend on the environment. Returns (args, snapshot or None). Raises ValueError or
    FileNotFoundError with a message for bad input."""
    name = args.env_id.lower()
    args.is_maze = name in maze_env.LAYOUTS
    if not args.is_maze:
        import urlb_env

        valid = list(maze_env.LAYOUTS) + list(urlb_env.DOMAINS) + list(urlb_env.TASKS)
        if name not in valid:
            raise ValueError(f"unknown env_id {args.env_id!r}; allowed: {', '.join(valid)}")
        if args.mode == "finetune" and name not in urlb_env.TASKS:
            raise ValueError(f"finetuning needs a URLB task, got {args.env_id!r}; allowed: {', '.join(urlb_env.TASKS)}")
    elif args.mode == "finetune":
        raise ValueError("the maze has no extrinsic reward to finetune on; finetune on a URLB task (e.g. walker_run)")
    args.env_id = name
    ignored = [f for f, where in SETTING_FLAGS.items()
               if (where == "maze") != args.is_maze and getattr(args, f) != getattr(Args, f)]
    if ignored:
        flags = ", ".join(f"--{f.replace('_', '-')}" for f in ignored)
        raise ValueError(f"{flags}: read only on {'URLB' if args.is_maze else 'the maze'}, not by this run on "
                         f"{args.env_id}: drop {'it' if len(ignored) == 1 else 'them'}")
    snapshot = None
    if args.from_scratch:  # the control: nothing pretrained, no skills
        if args.mode != "finetune" or args.snapshot_path:
            raise ValueError("--from-scratch is the finetuning control: use it with --mode finetune and without "
                             "--snapshot-path")
        if args.skill_dim not in (None, 0):
            raise ValueError(f"--from-scratch has no skills; drop --skill-dim={args.skill_dim}")
        if args.skill_type not in (Args.skill_type, "none"):  # the field's default: auto (or the script's fixed one)
            raise ValueError(f"--from-scratch has no skills; drop --skill-type={args.skill_type}")
        if args.exp_name == Path(__file__).stem:
            args.exp_name = "ddpg"
        args.skill_dim, args.skill_type = 0, "none"
    elif args.mode == "finetune":
        if not args.snapshot_path:
            raise ValueError("--mode finetune needs --snapshot-path PATH (a snapshot_<frames>.pt written by "
                             "pretraining), or --from-scratch for the control")
        snapshot = load_snapshot(args.snapshot_path, args)
        for k in ARCHITECTURE:  # the architecture comes from the snapshot
            given, stored = getattr(args, k), snapshot["args"][k]
            if given not in (None, "auto") and given != stored:
                raise ValueError(f"--{k.replace('_', '-')}={given} disagrees with the snapshot's {stored}")
            setattr(args, k, stored)
    elif args.snapshot_path:
        raise ValueError(f"--snapshot-path is read only by finetuning (--mode finetune); pretraining starts from fresh "
                         f"networks: drop --snapshot-path {args.snapshot_path}")
    kind = "maze" if args.is_maze else "URLB"  # the setting's column of DEFAULTS
    if args.num_train_frames is None:
        args.num_train_frames = DEFAULTS["num_train_frames"]["finetuning" if args.mode == "finetune" else kind]
    if args.batch_size is None:
        args.batch_size = DEFAULTS["batch_size"][kind]
    if args.hidden_dim is None:
        args.hidden_dim = DEFAULTS["hidden_dim"][kind]
    check_positive({"num_train_frames": args.num_train_frames, "batch_size": args.batch_size,
                    "hidden_dim": args.hidden_dim, "nstep": args.nstep, "update_every_steps": args.update_every_steps,
                    "num_eval_episodes": args.num_eval_episodes, "eval_every_frames": args.eval_every_frames,
                    "buffer_size": args.buffer_size, "num_eval_trajectories": args.num_eval_trajectories})
    check_positive({"seed": args.seed, "threads": args.threads, "num_seed_frames": args.num_seed_frames,
                    "checkpoint_every": args.checkpoint_every}, least=0)
    # the DDPG core's hidden x hidden layers (the actor's, two Q heads with gradients and Adam's two moments, their
    # two targets): a lower bound of what the networks need, checked before anything is allocated
    need, ram = 14 * 4 * args.hidden_dim**2, os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    if need > ram:
        raise ValueError(f"--hidden-dim {args.hidden_dim} needs at least {need / 2**30:,.0f} GiB for its networks, "
                         f"more than this machine's {ram / 2**30:.0f} GiB of memory")
    check_range(args, {"lr": (args.lr > 0, "> 0"), "gamma": (0 < args.gamma <= 1, "in (0, 1]"),
                       "critic_target_tau": (0 < args.critic_target_tau <= 1, "in (0, 1]"),
                       "stddev": (args.stddev >= 0, ">= 0"), "stddev_clip": (args.stddev_clip >= 0, ">= 0")})
    resolve_algorithm(args)
    check_schedule(args)
    args.run_name = f"{args.env_id}__{args.exp_name}__{args.seed}__{args.mode}"
    return args, snapshot


def check_positive(flags: dict[str, int], least: int = 1) -> None:
    bad = [f"--{k.replace('_', '-')}={v}" for k, v in flags.items() if v < least]
    if bad:
        kind = "positive integers" if least == 1 else f"integers >= {least}"
        raise ValueError(f"these flags must be {kind}: {', '.join(bad)}")


def check_range(args: Args, flags: dict[str, tuple[bool, str]]) -> None:
    """{flag: (whether its value is allowed, what is allowed)}: each value must also be finite."""
    for k, (ok, allowed) in flags.items():
        value = getattr(args, k)
        if not (ok and math.isfinite(value)):
            raise ValueError(f"--{k.replace('_', '-')} must be finite and {allowed}, got {value}")


def check_schedule(args: Args) -> None:
    """Refuse the schedules that cannot do what a run is for: a finetuning run that ends inside its skill sweep (no
    skill chosen), a batch larger than the replay buffer, no update."""
    n, capacity, every = args.num_train_frames, replay_capacity(args), args.update_every_steps
    skills = len(sweep_skills(args)) if args.mode == "finetune" else 0
    sweep = skills * args.sweep_steps_per_skill
    if sweep >= n:
        raise ValueError(f"--num-train-frames {n} ends inside the skill sweep ({skills} skills x "
                         f"--sweep-steps-per-skill {args.sweep_steps_per_skill} = {sweep} frames), so no skill would "
                         f"be chosen; allowed: --num-train-frames > {sweep}, or a shorter sweep")
    if args.batch_size > capacity:
        held = (f"--buffer-size {args.buffer_size}" if capacity == args.buffer_size else
                f"{capacity} rows, what --num-train-frames {n} fills")
        raise ValueError(f"--batch-size {args.batch_size} is more than the replay buffer holds ({held}); allowed: "
                         f"--batch-size <= {capacity}, or a larger --buffer-size / --num-train-frames")
    last_update = n - n % every  # updates fall on the multiples of --update-every-steps from --num-seed-frames on
    if last_update == 0:
        raise ValueError(f"--update-every-steps {every} is more than --num-train-frames {n}: no update would run; "
                         f"allowed: --update-every-steps <= {n}")
    if args.num_seed_frames > last_update:
        raise ValueError(f"--num-seed-frames {args.num_seed_frames} leaves no update: updates begin after the seed "
                         f"frames and the run ends at --num-train-frames {n}; allowed: --num-seed-frames <= "
                         f"{last_update}")
    if args.snapshot_frames != Args.snapshot_frames:  # the default names the paper's frames, past a short run's end
        if args.is_maze or args.mode == "finetune":
            writes = "maze pretraining writes one snapshot, at its end" if args.is_maze else "finetuning writes none"
            raise ValueError(f"--snapshot-frames is read only by URLB pretraining; {writes}: drop --snapshot-frames")
        outside = [f for f in args.snapshot_frames if not 1 <= f <= n]
        if outside:
            raise ValueError(f"--snapshot-frames {' '.join(map(str, outside))} lies outside the run, so no snapshot "
                             f"would be written there; allowed: 1 to --num-train-frames {n}")


def replay_capacity(args: Args) -> int:
    """Rows of the replay buffer: --buffer-size, or all the run writes if fewer (its frames and episode ends)."""
    return min(args.buffer_size, args.num_train_frames + args.num_train_frames // 10 + 10)


URLB_LAMBDA: dict[tuple[str, str], float] = {  # one line a domain
    ("walker", "incomplete"): 1000.0, ("walker", "hsic"): 1000.0,
    ("quadruped", "incomplete"): 100.0, ("quadruped", "hsic"): 1000.0,
    ("jaco", "incomplete"): 100.0, ("jaco", "hsic"): 1000.0,
}
"""HUSD's URLB lambda per (domain, --mmd-estimator): the rule's choice from each domain's pilot
(results/urlb_pilot/mmd_share.json, "choices"; tests/test_urlb_mmd.py ties the two). A domain and estimator
without a pilot has no default: --mmd-lambda is then required."""


def resolve_algorithm(args: Args) -> None:
    """HUSD's defaults and checks, after those every script shares: the skills by environment, kNN and MMD."""
    if args.skill_type == "none" and not args.from_scratch:  # the control's, which `resolve` sets
        raise ValueError("--skill-type none is only for --from-scratch, which sets it; allowed: auto, uniform, onehot")
    kind = "maze" if args.is_maze else "URLB"  # the setting's column of DEFAULTS
    if args.skill_type == "auto":
        args.skill_type = DEFAULTS["skill_type"][kind]
    if args.skill_dim is None:
        args.skill_dim = DEFAULTS["skill_dim"][args.skill_type]
    positive = {"skill_dim": args.skill_dim, "update_skill_every_step": args.update_skill_every_step,
                "num_sweep_skills": args.num_sweep_skills, "sweep_steps_per_skill": args.sweep_steps_per_skill,
                "knn_k": args.knn_k, "mmd_r": args.mmd_r}
    if args.from_scratch:
        del positive["skill_dim"]  # the control has none
    check_positive(positive)
    check_range(args, {"cpc_temperature": (args.cpc_temperature > 0, "> 0"), "knn_clip": (args.knn_clip >= 0, ">= 0")})
    if args.batch_size < 8:
        raise ValueError(f"--batch-size must be >= 8 for the kNN and MMD estimates, got {args.batch_size}")
    if args.knn_k >= args.batch_size:
        raise ValueError(f"--knn-k must be below --batch-size ({args.batch_size}), got {args.knn_k}")
    if not all(b > 0 and math.isfinite(b) for b in args.mmd_bandwidths) or not args.mmd_bandwidths:
        raise ValueError(f"--mmd-bandwidths must be positive and finite, got {args.mmd_bandwidths}")
    if args.mmd_lambda is None and kind == "maze":
        args.mmd_lambda = DEFAULTS["mmd_lambda"]["maze"]
    elif args.mmd_lambda is None:  # URLB's, from the pilots (URLB_LAMBDA); env_id is canonical: domain_task
        domain, est = args.env_id.split("_", 1)[0], args.mmd_estimator
        if (domain, est) not in URLB_LAMBDA:
            raise ValueError(f"--mmd-estimator {est} has no piloted lambda on {domain} (piloted: "
                             f"{', '.join(sorted(d for d, e in URLB_LAMBDA if e == est))}); pass --mmd-lambda")
        args.mmd_lambda = URLB_LAMBDA[(domain, est)]
    if args.mmd_lambda < 0 or not math.isfinite(args.mmd_lambda):
        raise ValueError(f"--mmd-lambda must be finite and >= 0, got {args.mmd_lambda}")
    if not (args.intrinsic_reward_scale > 0 and math.isfinite(args.intrinsic_reward_scale)):
        raise ValueError(f"--intrinsic-reward-scale must be finite and > 0, got {args.intrinsic_reward_scale}")


# ---------------------------------------------------------------------------------------------
# Plumbing: environments, the run folder, seeding
# ---------------------------------------------------------------------------------------------
def make_env(args: Args, seed: int, video_dir: Path | None = None):
    if args.is_maze:
        return maze_env.MazeEnv(args.env_id)
    import urlb_env

    return urlb_env.make_env(args.env_id, seed, capture_video=video_dir is not None, video_dir=video_dir)


def finished_run(args: Args, run_dir: Path) -> dict:
    """--resume of a complete run (done.json): nothing to do, if the flags agree with its config.json. Returns its
    done.json."""
    config = run_dir / "config.json"
    if config.exists():
        refuse_other_flags(args, json.loads(config.read_text()), f"the finished run in {run_dir}")
    print(f"{run_dir} is already complete (done.json); nothing to do")
    return json.loads((run_dir / "done.json").read_text())


def open_run_dir(args: Args, run_dir: Path) -> dict | None:
    """Check the run folder; with --resume, read its checkpoint (None: none there, the run starts from frame 0,
    saying so) and refuse one whose flags differ. A non-empty folder without --resume is never overwritten. The
    folder itself is made by RunLog, once everything has been checked."""
    ckpt_path = run_dir / "checkpoint.pt"
    checkpoint = None
    if run_dir.exists() and any(run_dir.iterdir()):
        if not args.resume:
            raise FileExistsError(f"run folder {run_dir} is not empty; pass --resume to continue it, or choose "
                                  "another --run-dir / --seed")
        if ckpt_path.exists():
            try:
                checkpoint = torch.load(ckpt_path, map_location="cpu", weights_only=False)
            except Exception as e:
                raise ValueError(f"{ckpt_path} is unreadable ({e}); move it away to restart the run from "
                                 "scratch") from e
            refuse_other_flags(args, checkpoint["args"], f"the checkpointed run in {run_dir}")
        elif (run_dir / "config.json").exists():
            print(f"--resume: {run_dir} holds no checkpoint.pt (stopped before its first); the run starts again "
                  "from frame 0")
    if args.resume and checkpoint is None and not (run_dir / "config.json").exists():
        print(f"--resume: no run in {run_dir} yet; it starts from frame 0")
    return checkpoint


def refuse_other_flags(args: Args, saved: dict, where: str) -> None:
    """--resume continues the same run only: refuse flags (but the run-control ones) that differ from `saved`, the
    flags of a checkpoint or of a finished run's config.json."""
    def as_json(d: dict) -> dict:  # as config.json keeps them: tuples as lists
        return json.loads(json.dumps(d, default=str))

    now, saved = as_json(asdict(args)), as_json(saved)
    defaults = as_json({f.name: f.default for f in fields(Args)})  # a flag added after that run: its default
    differ = [f"--{k.replace('_', '-')} ({saved.get(k, defaults[k])} there, {v} here)" for k, v in now.items()
              if k not in RUN_CONTROL_FLAGS and saved.get(k, defaults[k]) != v]
    if differ:
        raise ValueError(f"--resume: {', '.join(differ)} differ from {where}; only run-control flags such as "
                         "--threads or --checkpoint-every may change")


def seed_everything(args: Args) -> torch.device:
    """Seed the global generators (the networks' initialisation), set the threads; returns the device."""
    random.seed(args.seed)
    torch.manual_seed(args.seed)
    torch.backends.cudnn.deterministic = args.torch_deterministic
    if args.threads > 0 or args.is_maze:
        torch.set_num_threads(args.threads or 1)
    return torch.device("cuda" if torch.cuda.is_available() and args.cuda else "cpu")


# ---------------------------------------------------------------------------------------------
# Plumbing: snapshots and checkpoints
# ---------------------------------------------------------------------------------------------
@dataclass
class LoopState:
    """What the loop carries besides the agent, the buffer and the environments; a checkpoint saves all of it, so
    that a resumed run goes on exactly as the uninterrupted one."""

    step: int
    episode: int
    next_ckpt: int | None
    """the frame from which the next episode end writes a checkpoint (None: no checkpoints)"""
    rng: np.random.Generator
    """random actions, skills, replay sampling"""
    gen: torch.Generator
    """exploration noise"""
    rng_eval: np.random.Generator
    """evaluation's own streams, so that evaluating never changes training"""
    gen_eval: torch.Generator
    sweep_scores: np.ndarray
    """finetuning: each candidate skill's mean reward per step"""
    chosen_skill: np.ndarray | None
    n_updates: int
    sums: dict[str, torch.Tensor]
    """the metrics summed over the updates since the last log"""
    elapsed_s: float | None
    """training seconds of earlier processes of this run (None: not recorded)"""
    eval_s: float | None
    """of the run's seconds, those spent evaluating (None: not recorded by an earlier process)"""

    @classmethod
    def start(cls, args: Args, device: torch.device, num_candidates: int) -> LoopState:
        return cls(step=0, episode=0, next_ckpt=args.checkpoint_every or None,
                   rng=np.random.default_rng(args.seed), gen=torch.Generator(device=device).manual_seed(args.seed),
                   rng_eval=np.random.default_rng(args.seed + 1),
                   gen_eval=torch.Generator(device=device).manual_seed(args.seed + 1),
                   sweep_scores=np.zeros(num_candidates), chosen_skill=None, n_updates=0, sums={}, elapsed_s=0.0,
                   eval_s=0.0)


def checkpoint_if_due(run_dir: Path, args: Args, agent: Agent, rb: ReplayBuffer, loop: LoopState, env, eval_env,
                      log: RunLog, start_time: float) -> None:
    """At an episode end: checkpoint.pt and scalars.csv when the loop has reached the next checkpoint's frame (never
    at the last frame: the run's end writes what it needs); `start_time`: when this process's training began."""
    if loop.next_ckpt is not None and loop.next_ckpt <= loop.step < args.num_train_frames:
        loop.next_ckpt += args.checkpoint_every * max(1, (loop.step - loop.next_ckpt) // args.checkpoint_every + 1)
        check_finite(loop.sums, loop.step)  # never checkpoint a diverged run: the last good checkpoint stays
        log.write_scalars()
        save_checkpoint(run_dir, args, agent, rb, loop, env, eval_env, time.time() - start_time)


def save_checkpoint(run_dir: Path, args: Args, agent: Agent, rb: ReplayBuffer, loop: LoopState, env, eval_env,
                    seconds: float) -> None:
    """checkpoint.pt: the agent, the buffer, the loop's state and the environments' random streams; `seconds`: this
    process's training time so far."""
    atomic_save({"args": asdict(args), "step": loop.step, "episode": loop.episode, "next_ckpt": loop.next_ckpt,
                 "agent": {k: m.state_dict() for k, m in agent.modules().items()}, "buffer": rb.state_dict(),
                 "rng": loop.rng.bit_generator.state, "gen": loop.gen.get_state(),
                 "rng_eval": loop.rng_eval.bit_generator.state, "gen_eval": loop.gen_eval.get_state(),
                 "env_rng": env.unwrapped.rng_state(),
                 "eval_env_rng": None if eval_env is None else eval_env.unwrapped.rng_state(),
                 "sweep_scores": loop.sweep_scores, "chosen_skill": loop.chosen_skill,
                 "n_updates": loop.n_updates, "sums": loop.sums,
                 "elapsed_s": None if loop.elapsed_s is None else loop.elapsed_s + seconds, "eval_s": loop.eval_s},
                run_dir / "checkpoint.pt")


def restore_checkpoint(checkpoint: dict, agent: Agent, rb: ReplayBuffer, loop: LoopState, env, eval_env) -> None:
    """The inverse of `save_checkpoint`. Keys missing from older checkpoints read as: no partial log sums, no time."""
    for k, mod in agent.modules().items():
        mod.load_state_dict(checkpoint["agent"][k])
    rb.load_state_dict(checkpoint["buffer"])
    loop.rng.bit_generator.state = checkpoint["rng"]
    loop.gen.set_state(checkpoint["gen"])
    loop.rng_eval.bit_generator.state = checkpoint["rng_eval"]
    loop.gen_eval.set_state(checkpoint["gen_eval"])
    loop.step, loop.episode, loop.next_ckpt = checkpoint["step"], checkpoint["episode"], checkpoint["next_ckpt"]
    loop.sweep_scores, loop.chosen_skill = checkpoint["sweep_scores"], checkpoint["chosen_skill"]
    loop.n_updates = checkpoint.get("n_updates", 0)
    loop.sums = {k: v.to(agent.device) for k, v in checkpoint.get("sums", {}).items()}
    loop.elapsed_s, loop.eval_s = checkpoint.get("elapsed_s"), checkpoint.get("eval_s")
    env.unwrapped.set_rng_state(checkpoint["env_rng"])
    if eval_env is not None:
        eval_env.unwrapped.set_rng_state(checkpoint["eval_env_rng"])


def save_snapshot(agent: Agent, args: Args, obs_dim: int, act_dim: int, frame: int, run_dir: Path) -> None:
    domain = args.env_id
    if not args.is_maze:  # the maze needs no MuJoCo
        import urlb_env

        domain = urlb_env.domain_of(args.env_id)
    atomic_save({"format": SNAPSHOT_FORMAT, "exp_name": args.exp_name, "env_id": args.env_id, "domain": domain,
                 "obs_dim": obs_dim, "act_dim": act_dim, "args": asdict(args), "frame": frame, **agent.pretrained()},
                run_dir / f"snapshot_{frame}.pt")


def load_snapshot(path: str, args: Args) -> dict:
    """Read and check a pretraining snapshot before anything else is built. Raises a clear error for a
    missing or corrupt file, another algorithm, or another domain."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no snapshot at {p} (pretraining writes runs/<run>/snapshot_<frames>.pt)")
    try:
        snap = torch.load(p, map_location="cpu", weights_only=False)
    except Exception as e:
        raise ValueError(f"{p} is not a readable snapshot (corrupt or truncated?): {e}") from e
    if not isinstance(snap, dict) or snap.get("format") != SNAPSHOT_FORMAT or "actor" not in snap:
        raise ValueError(f"{p} is not a snapshot written by these scripts (format {SNAPSHOT_FORMAT})")
    if snap["exp_name"] != args.exp_name:
        raise ValueError(f"{p} was pretrained by {snap['exp_name']!r}, not {args.exp_name!r}: finetune it with "
                         f"{snap['exp_name']}.py")
    import urlb_env

    domain = urlb_env.domain_of(args.env_id)
    if snap["domain"] != domain:
        raise ValueError(f"{p} was pretrained on the {snap['domain']!r} domain; {args.env_id!r} belongs to {domain!r}")
    return snap


def load_pretrained(agent: Agent, snapshot: dict, args: Args, obs_dim: int, act_dim: int) -> None:
    """Finetuning's start: the actor and the critic trunk from pretraining, fresh Q heads, the target = the critic."""
    if (snapshot["obs_dim"], snapshot["act_dim"]) != (obs_dim, act_dim):
        raise ValueError(f"snapshot dims (obs {snapshot['obs_dim']}, act {snapshot['act_dim']}) do not match "
                         f"{args.env_id} (obs {obs_dim}, act {act_dim})")
    agent.actor.load_state_dict(snapshot["actor"])
    agent.critic.trunk.load_state_dict({k[len("trunk."):]: v for k, v in snapshot["critic"].items()
                                        if k.startswith("trunk.")})
    agent.critic_target.load_state_dict(agent.critic.state_dict())


def atomic_save(obj: dict, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def atomic_write_json(path: Path, obj: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2, default=float) + "\n")
    os.replace(tmp, path)


# ---------------------------------------------------------------------------------------------
# Plumbing: logging
# ---------------------------------------------------------------------------------------------
class RunLog:
    """The run's logs: config.json, TensorBoard events (and W&B with --track), eval.csv (one row per
    evaluation) and scalars.csv (every charts/ and losses/ scalar but the timing charts/SPS, as `tag,step,value`,
    rows sorted by tag then step; written at every checkpoint and at the end). A resumed run keeps the rows of
    both files up to its checkpoint and logs the later ones again."""

    def __init__(self, args: Args, run_dir: Path, device: torch.device, resumed_at: int | None):
        run_dir.mkdir(parents=True, exist_ok=True)  # the first write of the run, after every check
        config = write_config(args, run_dir, device, resumed_at)
        self.wandb = None  # W&B with --track: each scalar is logged to it when it is logged here (not synced from
        if args.track:  # the TensorBoard files, whose last events W&B's watcher can miss at the end of a run)
            import wandb

            wandb.init(project=args.wandb_project_name, entity=args.wandb_entity, config=config, name=args.run_name,
                       id=args.run_name, resume="allow", dir=str(run_dir))
            wandb.define_metric("*", step_metric="global_step")  # W&B's x axis: the run's frame, as TensorBoard's
            self.wandb = wandb
        from torch.utils.tensorboard import SummaryWriter

        # a resumed run's events replace those a killed process logged after the checkpoint
        self.writer = SummaryWriter(str(run_dir), purge_step=None if resumed_at is None else resumed_at + 1)
        self.eval_csv, self.scalars_csv = run_dir / "eval.csv", run_dir / "scalars.csv"
        keep = []  # rows written before the checkpoint survive a resume; later ones are redone
        if resumed_at is not None and self.eval_csv.exists():
            with self.eval_csv.open() as f:
                keep = [r for r in csv.DictReader(f) if int(r["frame"]) <= resumed_at]
        with self.eval_csv.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["frame", "episode_reward", "normalized_score"])
            w.writerows([[r["frame"], r["episode_reward"], r["normalized_score"]] for r in keep])
        self.scalars: dict[str, dict[int, float]] = {}  # tag -> step -> value (float32, as TensorBoard keeps it)
        if resumed_at is not None and self.scalars_csv.exists():
            with self.scalars_csv.open() as f:
                for r in csv.DictReader(f):
                    if int(r["step"]) <= resumed_at:
                        self.scalars.setdefault(r["tag"], {})[int(r["step"])] = float(r["value"])
        self.expert = None
        if not args.is_maze:
            import urlb_env

            task = urlb_env.pretrain_task(args.env_id) if args.mode == "pretrain" else args.env_id
            self.expert = urlb_env.expert_score(task, args.expert_table)

    def scalar(self, tag: str, value: float, step: int) -> None:
        self.writer.add_scalar(tag, value, step)
        if self.wandb is not None:
            self.wandb.log({tag: value, "global_step": step})
        if tag != "charts/SPS":  # a timing, not a result
            self.scalars.setdefault(tag, {})[step] = float(np.float32(value))

    def eval_row(self, frame: int, ret: float, score: float) -> None:
        self.writer.add_scalar("eval/episode_reward", ret, frame)
        self.writer.add_scalar("eval/normalized_score", score, frame)
        if self.wandb is not None:
            self.wandb.log({"eval/episode_reward": ret, "eval/normalized_score": score, "global_step": frame})
        with self.eval_csv.open("a", newline="") as f:
            csv.writer(f).writerow([frame, f"{ret:.4f}", f"{score:.6f}"])

    def write_scalars(self) -> None:
        rows = [f"{tag},{step},{value:.6g}" for tag in sorted(self.scalars) for step, value in
                sorted(self.scalars[tag].items())]
        tmp = self.scalars_csv.with_name(self.scalars_csv.name + ".tmp")
        tmp.write_text("\n".join(["tag,step,value", *rows]) + "\n")
        os.replace(tmp, self.scalars_csv)

    def close(self) -> None:
        self.write_scalars()
        self.writer.close()
        if self.wandb is not None:  # ends the W&B run with this one (a process may run several: tests, the bench)
            self.wandb.finish()


def write_config(args: Args, run_dir: Path, device: torch.device, resumed_at: int | None) -> dict:
    """config.json: every flag (`cuda`: the device used, not the flag), this machine's CPU (`cpu`: its model name;
    `cpu_info`: `cpu_info()`), library versions and the commit that began the run (a resumed run adds the frame,
    commit and CPU of each resume)."""
    config = {**asdict(args), "cuda": device.type == "cuda", "cpu": cpu_model(), "cpu_info": cpu_info(),
              "versions": {"python": sys.version.split()[0], "torch": torch.__version__, "numpy": np.__version__},
              "git_commit": git_commit()}
    if resumed_at is not None and (run_dir / "config.json").exists():  # keep the commit that began the run
        try:
            began = json.loads((run_dir / "config.json").read_text())
        except ValueError:  # unreadable: the first commit is unknown
            began = {"git_commit": None}
        config["resumed_at"] = [*began.get("resumed_at", []), {"frame": resumed_at, "git_commit": config["git_commit"],
                                                                "cpu": config["cpu"], "cpu_info": config["cpu_info"]}]
        config["cpu"], config["cpu_info"] = began.get("cpu"), began.get("cpu_info")
        config["git_commit"] = began.get("git_commit")
    (run_dir / "config.json").write_text(json.dumps(config, indent=2, default=str) + "\n")
    return config


def cpu_model() -> str | None:
    """This machine's CPU (Linux's /proc/cpuinfo "model name"), None where it cannot be read: a run's float results
    follow its CPU's numerical kernels (docs/contributing.md, reproducibility)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or None


def cpu_info() -> dict:
    """The machine of a run's numbers, for config.json and done.json: the CPU as Linux's /proc/cpuinfo gives it
    (vendor, family, model, stepping, model name, and those of `isa` it has: the instruction sets that change the
    libraries' code paths, so speed and float bits), elsewhere what `platform` gives; the logical CPUs and torch's
    threads; torch's CPU code path and its MKL version; the C library; the variables that pin code paths."""
    isa = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512_bf16", "avx512_fp16", "amx_bf16", "amx_tile")
    pins = ("MKL_", "ATEN_", "NPY_", "ONEDNN_", "DNNL_", "OMP_", "OPENBLAS_", "GLIBC_")
    try:
        first = Path("/proc/cpuinfo").read_text().split("\n\n")[0]
        field = dict(re.findall(r"^([^\t:]+?)\s*:\s*(.*)$", first, flags=re.M))
        flags = set((field.get("flags") or field.get("Features") or "").split())
        info: dict = {"vendor": field.get("vendor_id") or field.get("CPU implementer"),
                      "family": field.get("cpu family") or field.get("CPU architecture"),
                      "model": field.get("model") or field.get("CPU part"),
                      "stepping": field.get("stepping") or field.get("CPU revision"),
                      "model_name": field.get("model name"), "flags": [f for f in isa if f in flags]}
    except OSError:  # not Linux
        info = {"platform": platform.platform(), "processor": platform.processor() or platform.machine()}
    mkl = re.search(r"Math Kernel Library Version ([\d.]+)", torch.__config__.show())
    info.update({"logical_cpus": os.cpu_count(), "torch_threads": torch.get_num_threads(),
                 "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(), "torch": torch.__version__,
                 "mkl": mkl.group(1) if mkl else None if torch.backends.mkl.is_available() else "none",
                 "libc": " ".join(platform.libc_ver()).strip() or None,
                 "env": {k: v for k, v in sorted(os.environ.items()) if k.startswith(pins)}})
    return info


def git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent, capture_output=True, text=True,
                             timeout=5)
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None



def check_finite(sums: dict[str, torch.Tensor], step: int) -> None:
    """Stop with a clear message when a logged loss or reward went NaN or inf (sums since the last log)."""
    if not sums:
        return
    bad = [k for k, v in sums.items() if not torch.isfinite(v).all()]
    if bad:
        raise FloatingPointError(f"non-finite {', '.join(bad)} at or before step {step}; the run stops here and "
                                 "keeps its last checkpoint (lower the learning rate or --mmd-lambda)")


# ---------------------------------------------------------------------------------------------
# Plumbing: the command line, errors as one line
# ---------------------------------------------------------------------------------------------
if __name__ == "__main__":
    cli_args = tyro.cli(Args)
    try:
        main(cli_args)
    except (ValueError, OSError, FloatingPointError) as e:  # bad input, missing files or libraries, divergence
        sys.exit(f"error: {e}")
    except (MemoryError, RuntimeError) as e:  # an allocation that cannot succeed, e.g. a huge --hidden-dim
        text = str(e)
        if not isinstance(e, MemoryError) and "allocate" not in text and "out of memory" not in text:
            raise
        asked = re.search(r"allocate (\d+) bytes", text)
        detail = f"{int(asked.group(1)) / 2**30:,.1f} GiB requested" if asked else text.splitlines()[0] if text else ""
        sys.exit(f"error: out of memory ({detail}); lower --hidden-dim, --batch-size or --buffer-size")
