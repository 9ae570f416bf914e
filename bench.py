"""Benchmarks: `python bench.py [mmd] [maze] ...` (no argument: every section).

Each section writes `results/bench/<section>.json` and prints a Markdown table for the README.
Timings are medians over repeated calls, the calls of one section interleaved round-robin so that
load from a noisy neighbour hits every candidate alike; ratios are taken between medians of one run.
"""

from __future__ import annotations

import json
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from torch import nn

OUT_DIR = Path(__file__).resolve().parent / "results" / "bench"


def interleaved_medians(fns: dict[str, Callable[[], object]], reps: int, warmup: int = 3) -> dict[str, float]:
    """Median seconds per call of each function, calling them round-robin `reps` times."""
    for fn in fns.values():
        for _ in range(warmup):
            fn()
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(reps):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {name: statistics.median(ts) for name, ts in times.items()}


def machine_info() -> dict:
    return {"python": platform.python_version(), "torch": torch.__version__, "numpy": np.__version__,
            "cpu": platform.processor() or platform.machine(), "threads": torch.get_num_threads()}


def write(section: str, payload: dict, table: str) -> None:
    OUT_DIR.mkdir(parents=True, exist_ok=True)
    payload = {"section": section, "machine": machine_info(), **payload}
    (OUT_DIR / f"{section}.json").write_text(json.dumps(payload, indent=2) + "\n")
    (OUT_DIR / f"{section}.md").write_text(table + "\n")
    print(table)


# ---------------------------------------------------------------------------------------------
# mmd: the shared kernel statistics against one URLB-size DDPG update
# ---------------------------------------------------------------------------------------------
def _ddpg_update_fn(obs_dim: int = 24, skill_dim: int = 64, act_dim: int = 6, hidden: int = 1024,
                    batch: int = 1024) -> Callable[[], None]:
    """One URLB DDPG update (spec urlb.md section 1): critic step with 3-step targets, actor step,
    Polyak averaging, at the URLB size. The yardstick for the cost of the reward computations."""
    inp = obs_dim + skill_dim

    def critic() -> nn.Module:
        trunk = nn.Sequential(nn.Linear(inp + act_dim, hidden), nn.LayerNorm(hidden), nn.Tanh())
        heads = [nn.Sequential(nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, 1)) for _ in range(2)]
        return nn.ModuleList([trunk, *heads])

    def q(c: nn.Module, x: torch.Tensor, a: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = c[0](torch.cat([x, a], 1))
        return c[1](h), c[2](h)

    actor = nn.Sequential(nn.Linear(inp, hidden), nn.LayerNorm(hidden), nn.Tanh(), nn.Linear(hidden, hidden),
                          nn.ReLU(), nn.Linear(hidden, act_dim), nn.Tanh())
    crit, crit_t = critic(), critic()
    crit_t.load_state_dict(crit.state_dict())
    opt_a = torch.optim.Adam(actor.parameters(), lr=1e-4)
    opt_c = torch.optim.Adam(crit.parameters(), lr=1e-4)
    x, x2 = torch.randn(batch, inp), torch.randn(batch, inp)
    a, r = torch.rand(batch, act_dim) * 2 - 1, torch.randn(batch, 1)

    def update() -> None:
        with torch.no_grad():
            mu = actor(x2)
            a2 = (mu + (0.2 * torch.randn_like(mu)).clamp(-0.3, 0.3)).clamp(-1, 1)
            y = r + 0.99**3 * torch.min(*q(crit_t, x2, a2))
        q1, q2 = q(crit, x, a)
        loss_c = ((q1 - y) ** 2).mean() + ((q2 - y) ** 2).mean()
        opt_c.zero_grad(set_to_none=True)
        loss_c.backward()
        opt_c.step()
        mu = actor(x)
        pi = (mu + (0.2 * torch.randn_like(mu)).clamp(-0.3, 0.3)).clamp(-1, 1)
        loss_a = -torch.min(*q(crit, x, pi)).mean()
        opt_a.zero_grad(set_to_none=True)
        loss_a.backward()
        opt_a.step()
        with torch.no_grad():
            for p, pt in zip(crit.parameters(), crit_t.parameters(), strict=True):
                pt.lerp_(p, 0.01)

    return update


def bench_mmd(reps: int = 40) -> None:
    import mmd

    B, R, dim = 1024, 250, 64
    bw = torch.linspace(0.1, 1.0, 5)
    g = torch.Generator().manual_seed(0)
    s = nn.functional.normalize(torch.randn(B, dim, generator=g), dim=1)
    z = nn.functional.normalize(torch.randn(B, dim, generator=g), dim=1)
    zp = z[torch.randperm(B, generator=g)]
    x, y = torch.cat([s, z], 1), torch.cat([s, zp], 1)
    fns = {
        "skill_mmd_reward": lambda: mmd.skill_mmd_reward(s, z, zp, bw, R),
        "mmd2_incomplete": lambda: mmd.mmd2_incomplete(x, y, bw, R),
        "mmd2_unbiased": lambda: mmd.mmd2_unbiased(x, y, bw),
        "particle_entropy_reward": lambda: mmd.particle_entropy_reward(s, s, 16),
        "ddpg_update": _ddpg_update_fn(),
    }
    med = interleaved_medians(fns, reps)
    # Scaling: the complete statistic is O(N^2), the incomplete one O(N R); at N = 1024 they differ
    # by only ~3.5x in kernel evaluations (3 N^2 against 4 (R N - R(R+1)/2)), so show larger N too.
    scaling = {}
    for n in (2048, 4096):
        xs, ys = torch.randn(n, 2 * dim, generator=g), torch.randn(n, 2 * dim, generator=g)
        m = interleaved_medians({"mmd2_incomplete": lambda xs=xs, ys=ys: mmd.mmd2_incomplete(xs, ys, bw, R),
                                 "mmd2_unbiased": lambda xs=xs, ys=ys: mmd.mmd2_unbiased(xs, ys, bw)},
                                max(5, reps // 8), warmup=1)
        scaling[n] = {**m, "ratio": m["mmd2_unbiased"] / m["mmd2_incomplete"]}
    ddpg = med["ddpg_update"]
    rows = [f"| `{name}` | {t * 1e3:.2f} | {100 * t / ddpg:.1f}% |" for name, t in med.items()]
    ratio = med["mmd2_unbiased"] / med["mmd2_incomplete"]
    table = "\n".join([
        f"B = {B}, R = {R}, L = 5 bandwidths, {dim}-dim state and skill features (128-dim concatenation "
        f"for the two-sample estimators), float32, {torch.get_num_threads()} threads; median of {reps} "
        "interleaved calls.", "",
        "| call | median ms | share of a DDPG update |", "|---|---|---|", *rows, "",
        f"`skill_mmd_reward` / DDPG update = {med['skill_mmd_reward'] / ddpg:.3f} (target <= 0.10); "
        f"complete / incomplete = {ratio:.2f}x (target >= 5x).", "",
        "| N (R = 250) | `mmd2_incomplete` ms | `mmd2_unbiased` ms | complete / incomplete |", "|---|---|---|---|",
        f"| {B} | {med['mmd2_incomplete'] * 1e3:.1f} | {med['mmd2_unbiased'] * 1e3:.1f} | {ratio:.2f}x |",
        *[f"| {n} | {m['mmd2_incomplete'] * 1e3:.1f} | {m['mmd2_unbiased'] * 1e3:.1f} | {m['ratio']:.2f}x |"
          for n, m in scaling.items()],
    ])
    write("mmd", {"B": B, "R": R, "L": 5, "dim": dim, "reps": reps, "median_s": med,
                  "reward_over_ddpg": med["skill_mmd_reward"] / ddpg, "complete_over_incomplete": ratio,
                  "scaling": scaling}, table)


# ---------------------------------------------------------------------------------------------
# maze: batched dynamics
# ---------------------------------------------------------------------------------------------
def bench_maze(reps: int = 300) -> None:
    import maze_env

    lay = maze_env.LAYOUTS["square_tree"]
    rng = np.random.default_rng(0)
    fns, state = {}, {}
    for n in (1, 1000):
        # start from a spread of positions (a random walk) so that the calls mix free moves and wall hits
        state[n] = maze_env.random_walk(lay, n, 30, seed=n)[:, -1]
        actions = rng.uniform(-1, 1, size=(64, n, 2))

        def call(n: int = n, actions: np.ndarray = actions) -> None:
            state[n] = maze_env.step_batch(lay, state[n], actions[rng.integers(64)])

        fns[f"N={n}"] = call
    med = interleaved_medians(fns, reps)
    rates = {name: int(name[2:]) / t for name, t in med.items()}
    rows = [f"| {name[2:]} | {t * 1e6:.0f} | {rates[name]:,.0f} |" for name, t in med.items()]
    table = "\n".join([
        f"`step_batch` on square_tree, uniform random actions, median of {reps} interleaved calls.", "",
        "| agents N | µs per call | agent-steps per second |", "|---|---|---|", *rows, "",
        f"Target: >= 1,000,000 agent-steps/s at N = 1000: {rates['N=1000']:,.0f}.",
    ])
    write("maze", {"layout": "square_tree", "reps": reps, "median_s": med, "agent_steps_per_s": rates}, table)


# ---------------------------------------------------------------------------------------------
# urlb: environment steps per second
# ---------------------------------------------------------------------------------------------
def bench_urlb(steps: int = 2000, rounds: int = 3) -> None:
    import urlb_env

    results = {}
    for task in ("walker_stand", "quadruped_walk", "jaco_reach_top_left"):
        env = urlb_env.make_env(task, seed=0)
        rng = np.random.default_rng(0)
        env.reset(seed=0)
        rates = []
        for _ in range(rounds):
            t0 = time.perf_counter()
            for _ in range(steps):
                _, _, _, trunc, _ = env.step(rng.uniform(-1, 1, env.action_space.shape))
                if trunc:
                    env.reset()
            rates.append(steps / (time.perf_counter() - t0))
        results[task] = statistics.median(rates)
    rows = [f"| {t} | {r:,.0f} | {2_000_000 / r / 60:.0f} |" for t, r in results.items()]
    table = "\n".join([
        f"Random actions, resets included, median of {rounds} rounds of {steps} steps.", "",
        "| task | env steps per second | minutes of env time for 2M frames |", "|---|---|---|", *rows,
    ])
    write("urlb", {"steps": steps, "rounds": rounds, "steps_per_s": results}, table)


SECTIONS: dict[str, Callable[[], None]] = {"mmd": bench_mmd, "maze": bench_maze, "urlb": bench_urlb}


if __name__ == "__main__":
    names = sys.argv[1:] or list(SECTIONS)
    unknown = [n for n in names if n not in SECTIONS]
    if unknown:
        sys.exit(f"unknown bench section(s) {unknown}; allowed: {', '.join(SECTIONS)}")
    torch.set_num_threads(min(2, torch.get_num_threads()))
    for name in names:
        print(f"## bench: {name}")
        SECTIONS[name]()
