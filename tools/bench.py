"""Benchmarks: `python -m tools.bench [mmd] [maze] ...` (no argument: every section).

Each section writes `results/bench/<section>.json` and `<section>.md` (its Markdown table) and rebuilds
`docs/benchmarks.md` from the `.md` files of every section (`python -m tools.bench --docs`: only the page).
Timings are medians over repeated calls, the calls of one section interleaved round-robin so that
load from a noisy neighbour hits every candidate alike; ratios are taken between medians of one run.
"""

from __future__ import annotations

import json
import platform
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import tyro
from torch import nn

ROOT = Path(__file__).resolve().parent.parent  # the repository root (this file is in tools/)
OUT_DIR = ROOT / "results" / "bench"
DOCS_PAGE = ROOT / "docs" / "benchmarks.md"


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


def matmul_gflops(reps: int = 20) -> float:
    """The machine's speed right now: float32 1024^3 matrix products per second, in GFLOP/s. This
    shared machine's speed drifts (2x within one session was seen), so every table carries it."""
    a, b = torch.randn(1024, 1024), torch.randn(1024, 1024)
    med = interleaved_medians({"mm": lambda: a @ b}, reps)["mm"]
    return 2 * 1024**3 / med / 1e9


def machine_info() -> dict:
    """A section's machine: library versions, threads, the speed now, and the CPU as the algorithm scripts record
    it in a run's config.json (`cpu_info`: vendor, family, model, stepping, flags, torch's code path, MKL)."""
    from husd_ddpg import cpu_info

    return {"python": platform.python_version(), "torch": torch.__version__, "numpy": np.__version__,
            "cpu": platform.processor() or platform.machine(), "cpu_info": cpu_info(),
            "threads": torch.get_num_threads(), "matmul_gflops": round(matmul_gflops(), 1)}


def machine_line(machine: dict) -> str:
    """The page's line under a section's table: the CPU its `.json` records, or that it records none."""
    c = machine.get("cpu_info")
    if not c:
        return (f"CPU: not recorded (this section's `.json` gives only `{machine.get('cpu')}`, "
                f"{machine.get('threads')} threads; torch {machine.get('torch')}).")
    if "vendor" not in c:  # off Linux: what platform gives
        cpu = f"{c.get('processor')} ({c.get('platform')})"
    else:
        cpu = (f"{c.get('model_name')} ({c.get('vendor')}, family {c.get('family')}, model {c.get('model')}, "
               f"stepping {c.get('stepping')}; {' '.join(c.get('flags') or []) or 'none of the ISA flags'})")
    return (f"CPU: {cpu}, {c.get('logical_cpus')} logical CPUs, {machine.get('threads')} threads; torch "
            f"{c.get('torch')} ({c.get('torch_cpu_capability')} kernels), MKL {c.get('mkl')}.")


def write(section: str, payload: dict, table: str) -> None:
    OUT_DIR.mkdir(parents=True, exist_ok=True)
    info = machine_info()
    payload = {"section": section, "machine": info, **payload}
    table += (f"\n\nMachine speed during this section: {info['matmul_gflops']} GFLOP/s (float32 1024^3 matmul, "
              f"{info['threads']} threads).")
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
        "skill_hsic_reward": lambda: mmd.skill_hsic_reward(s, z, bw),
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
    # The reduced study's size: batch and width 256 (R capped at B / 2 - 1 as husd_ddpg.py does)
    b2 = 256
    s2, z2, zp2 = s[:b2], z[:b2], zp[:b2]
    small = interleaved_medians({"skill_mmd_reward": lambda: mmd.skill_mmd_reward(s2, z2, zp2, bw, b2 // 2 - 1),
                                 "skill_hsic_reward": lambda: mmd.skill_hsic_reward(s2, z2, bw),
                                 "ddpg_update": _ddpg_update_fn(hidden=b2, batch=b2)}, reps)
    ddpg = med["ddpg_update"]
    rows = [f"| `{name}` | {t * 1e3:.2f} | {100 * t / ddpg:.1f}% |" for name, t in med.items()]
    ratio = med["mmd2_unbiased"] / med["mmd2_incomplete"]
    table = "\n".join([
        f"B = {B}, R = {R}, L = 5 bandwidths, {dim}-dim state and skill features (128-dim concatenation "
        f"for the two-sample estimators), float32, {torch.get_num_threads()} threads; median of {reps} "
        "interleaved calls.", "",
        "| call | median ms | share of a DDPG update |", "|---|---|---|", *rows, "",
        f"`skill_mmd_reward` / DDPG update = {med['skill_mmd_reward'] / ddpg:.3f}; "
        f"`skill_hsic_reward` / DDPG update = {med['skill_hsic_reward'] / ddpg:.3f}; "
        f"complete / incomplete = {ratio:.2f}x.", "",
        f"At the reduced study's size (B = width = {b2}, R = {b2 // 2 - 1}; median of {reps} interleaved calls):", "",
        "| call | median ms | share of a DDPG update (width 256, batch 256) |", "|---|---|---|",
        *[f"| `{name}` | {t * 1e3:.2f} | {100 * t / small['ddpg_update']:.1f}% |" for name, t in small.items()], "",
        "| N (R = 250) | `mmd2_incomplete` ms | `mmd2_unbiased` ms | complete / incomplete |", "|---|---|---|---|",
        f"| {B} | {med['mmd2_incomplete'] * 1e3:.1f} | {med['mmd2_unbiased'] * 1e3:.1f} | {ratio:.2f}x |",
        *[f"| {n} | {m['mmd2_incomplete'] * 1e3:.1f} | {m['mmd2_unbiased'] * 1e3:.1f} | {m['ratio']:.2f}x |"
          for n, m in scaling.items()],
    ])
    write("mmd", {"B": B, "R": R, "L": 5, "dim": dim, "reps": reps, "median_s": med,
                  "reward_over_ddpg": med["skill_mmd_reward"] / ddpg,
                  "hsic_over_ddpg": med["skill_hsic_reward"] / ddpg, "small": {"B": b2, "median_s": small},
                  "complete_over_incomplete": ratio,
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
        "| agents N | µs per call | agent-steps per second |", "|---|---|---|", *rows,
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


# ---------------------------------------------------------------------------------------------
# agents: one update of each algorithm, its parts, and whole training loops
# ---------------------------------------------------------------------------------------------
AGENT_SCRIPTS = ("cic_ddpg", "husd_ddpg", "apt_ddpg", "becl_ddpg", "moss_ddpg")


def _agent_and_batch(mod, env_id: str, obs_dim: int, act_dim: int):
    args, _ = mod.resolve(mod.Args(env_id=env_id))
    agent = mod.Agent(args, obs_dim, act_dim, torch.device("cpu"))
    rng = np.random.default_rng(0)
    rb = mod.ReplayBuffer(20 * 51 * 4, obs_dim, act_dim, args.skill_dim, args.nstep, args.gamma)
    for _ in range(4 * 20):  # 80 short episodes of random data
        skill = mod.sample_skill(args, rng)
        for t in range(50):
            rb.add(rng.normal(size=obs_dim), rng.uniform(-1, 1, act_dim), 0.0, skill, t == 0)
        rb.add(rng.normal(size=obs_dim), None, 0.0, skill, False)
    return args, agent, rb, rng


def update_parts(agent, b: dict[str, torch.Tensor], gen: torch.Generator) -> dict[str, Callable[[], object]]:
    """The parts of an agent's update as separate calls on one batch `b` (BeCL's update runs its representation
    step three times, on three batches)."""
    x = torch.cat([b["obs"], b["skill"]], 1)
    next_x = torch.cat([b["next_obs"], b["skill"]], 1)
    return {"representation": lambda: agent.update_representation(b), "reward": lambda: agent.intrinsic_reward(b),
            "critic": lambda: agent.update_critic(x, b["action"], b["reward"], b["discount"], next_x, gen),
            "actor": lambda: agent.update_actor(x, gen)}


def bench_agents(reps: int = 15) -> None:
    import importlib

    scripts = [s for s in AGENT_SCRIPTS if (ROOT / f"{s}.py").exists()]
    sizes = {"maze": ("square_a", 2, 2), "urlb": ("walker", 24, 6)}
    threads = torch.get_num_threads()  # a maze run sets 1 thread for the process: restored after each loop
    med: dict[str, dict[str, dict[str, float]]] = {}
    batches: dict[str, tuple[int, int]] = {}
    mm_a, mm_b = torch.randn(1024, 1024), torch.randn(1024, 1024)
    yardstick: dict[str, float] = {}  # seconds of one float32 1024^3 matmul, interleaved with the updates
    for size, (env_id, obs_dim, act_dim) in sizes.items():
        fns = {"yardstick/matmul": lambda: mm_a @ mm_b}  # the machine's drift is measured in the same rounds
        for script in scripts:
            mod = importlib.import_module(script)
            args, agent, rb, rng = _agent_and_batch(mod, env_id, obs_dim, act_dim)
            batches[size] = (args.batch_size, args.hidden_dim)
            gen = torch.Generator().manual_seed(0)
            batch = mod.to_torch(rb.sample(args.batch_size, rng), agent.device)

            def update(agent=agent, rb=rb, rng=rng, gen=gen) -> None:  # the update training runs, sampling included
                agent.update(rb, rng, gen, True)

            fns[f"{script}/update"] = update
            for part, fn in update_parts(agent, batch, gen).items():
                fns[f"{script}/{part}"] = fn
        m = interleaved_medians(fns, reps if size == "urlb" else 4 * reps)
        yardstick[size] = m.pop("yardstick/matmul")
        med[size] = {s: {k.split("/", 1)[1]: v for k, v in m.items() if k.startswith(s + "/")} for s in scripts}

    # whole pretraining loops (env, acting, replay, updates), maze and walker, in frames per second
    loops = {}
    for script in scripts:
        mod = importlib.import_module(script)
        for size, kw in {"maze": {"env_id": "square_a", "num_train_frames": 4000, "num_seed_frames": 2000},
                         "urlb": {"env_id": "walker", "num_train_frames": 1100, "num_seed_frames": 1000,
                                  "eval_every_frames": 10**9, "buffer_size": 5000, "threads": threads}}.items():
            with tempfile.TemporaryDirectory() as d:
                t0 = time.perf_counter()
                mod.main(mod.Args(run_dir=d, progress=False, **kw))
                seconds = time.perf_counter() - t0
                torch.set_num_threads(threads)
            loops.setdefault(script, {})[size] = {"frames": kw["num_train_frames"], "seconds": seconds,
                                                  "fps": kw["num_train_frames"] / seconds}

    base = "cic_ddpg" if "cic_ddpg" in scripts else scripts[0]
    maze_batch, maze_hidden = batches["maze"]
    lines = [f"Median of interleaved calls ({4 * reps} at the maze size: square_a defaults, batch {maze_batch}, "
             f"hidden {maze_hidden}; "
             f"{reps} at the URLB size: walker, batch 1024, hidden 1024), one process, "
             f"{threads} threads (the walker loops too; the maze loops use the scripts' default, 1). Parts are timed "
             "separately on one batch.", ""]
    for size in sizes:
        gflops = 2 * 1024**3 / yardstick[size] / 1e9
        lines += [f"**{size} size** (yardstick in the same rounds: {yardstick[size] * 1e3:.1f} ms per float32 "
                  f"1024^3 matmul, {gflops:.0f} GFLOP/s)", "",
                  "| script | update ms | updates/s | vs " + base + " | update / matmul | parts (ms) |",
                  "|---|---|---|---|---|---|"]
        for script in scripts:
            m = med[size][script]
            parts = ", ".join(f"{k} {v * 1e3:.1f}" for k, v in m.items() if k != "update")
            lines.append(f"| {script} | {m['update'] * 1e3:.1f} | {1 / m['update']:.1f} | "
                         f"{m['update'] / med[size][base]['update']:.2f} | {m['update'] / yardstick[size]:.1f} | "
                         f"{parts} |")
        lines += ["", "(update / matmul: the update's cost in yardstick matmuls, which drifts less with the "
                  "machine's speed than milliseconds do)", ""]
    lines += ["Whole pretraining loops (environment, acting, replay and updates; the first frames are random "
              "seeding without updates, so the rate is an upper bound of the steady state):", "",
              "| script | maze: frames, s, frames/s | walker: frames, s, frames/s |", "|---|---|---|"]
    for script, ls in loops.items():
        cells = [f"{v['frames']}, {v['seconds']:.1f}, {v['fps']:.0f}" for v in ls.values()]
        lines.append(f"| {script} | {' | '.join(cells)} |")
    write("agents", {"reps": reps, "median_s": med, "yardstick_matmul_s": yardstick, "loops": loops},
          "\n".join(lines))


# ---------------------------------------------------------------------------------------------
# stages: what a reduced URLB study costs on the machine that runs it (walker pretraining at width and batch 256)
# ---------------------------------------------------------------------------------------------
def bench_stages(frames: int = 6000, width: int = 256) -> None:
    """Walker pretraining of every method at hidden = batch = `width`, one thread, two runs side by side
    (as a local sweep runs them): frames per second over `frames` frames after `width` seed frames."""
    import subprocess

    scripts = [s for s in AGENT_SCRIPTS if (ROOT / f"{s}.py").exists()]
    results: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory() as d:
        for i in range(0, len(scripts), 2):
            procs = {}
            for script in scripts[i:i + 2]:
                cmd = [sys.executable, str(ROOT / f"{script}.py"), "--env-id", "walker",
                       "--num-train-frames", str(frames + width), "--num-seed-frames", str(width),
                       "--hidden-dim", str(width), "--batch-size", str(width), "--eval-every-frames", str(10**9),
                       "--threads", "1", "--no-progress", "--run-dir", f"{d}/{script}", "--buffer-size", "20000",
                       "--num-eval-episodes", "1"]
                procs[script] = (time.perf_counter(), subprocess.Popen(cmd, stdout=subprocess.DEVNULL))
            for script, (t0, proc) in procs.items():
                if proc.wait() != 0:
                    raise RuntimeError(f"bench stages: {script} failed")
                seconds = time.perf_counter() - t0
                results[script] = {"frames": frames + width, "seconds": seconds, "fps": (frames + width) / seconds}
    lines = [f"Walker pretraining at hidden {width}, batch {width}, one thread per run, two runs side by side: "
             f"{frames + width:,} frames ({width} random seed frames, then an update every 2 frames), including "
             "start-up and one final evaluation episode.", "",
             "| script | seconds | frames/s | hours per 250k frames |", "|---|---|---|---|"]
    for script, r in results.items():
        lines.append(f"| {script} | {r['seconds']:.1f} | {r['fps']:.1f} | {250_000 / r['fps'] / 3600:.2f} |")
    write("stages", {"frames": frames + width, "width": width, "pretrain": results}, "\n".join(lines))


def bench_batch(frames: int = 2000, width: int = 256, batches: tuple[int, ...] = (256, 1024)) -> None:
    """Quadruped pretraining of HUSD and CIC at hidden `width` and each batch size, one thread per run, the two
    batch sizes of a script side by side: what a row at the paper's batch (1024) costs against the reduced
    study's (256)."""
    import subprocess

    results: dict[str, dict[str, float]] = {}
    seed_frames = max(batches)
    with tempfile.TemporaryDirectory() as d:
        for script in ("husd_ddpg", "cic_ddpg"):
            procs = {}
            for b in batches:
                cmd = [sys.executable, str(ROOT / f"{script}.py"), "--env-id", "quadruped",
                       "--num-train-frames", str(frames + seed_frames), "--num-seed-frames", str(seed_frames),
                       "--hidden-dim", str(width), "--batch-size", str(b), "--eval-every-frames", str(10**9),
                       "--threads", "1", "--no-progress", "--run-dir", f"{d}/{script}_{b}", "--buffer-size", "20000",
                       "--num-eval-episodes", "1"]
                procs[f"{script} batch {b}"] = (time.perf_counter(), subprocess.Popen(cmd, stdout=subprocess.DEVNULL))
            for name, (t0, proc) in procs.items():
                if proc.wait() != 0:
                    raise RuntimeError(f"bench batch: {name} failed")
                seconds = time.perf_counter() - t0
                results[name] = {"frames": frames + seed_frames, "seconds": seconds,
                                 "fps": (frames + seed_frames) / seconds}
    lines = [f"Quadruped pretraining at hidden {width}, one thread per run, the two batch sizes of a script side by "
             f"side: {frames + seed_frames:,} frames ({seed_frames} random seed frames, then an update every 2 "
             "frames), including start-up and one final evaluation episode.", "",
             "| run | seconds | frames/s | hours per 250k frames |", "|---|---|---|---|"]
    for name, r in results.items():
        lines.append(f"| {name} | {r['seconds']:.1f} | {r['fps']:.1f} | {250_000 / r['fps'] / 3600:.2f} |")
    ratios = {s: results[f"{s} batch {batches[0]}"]["fps"] / results[f"{s} batch {batches[-1]}"]["fps"]
              for s in ("husd_ddpg", "cic_ddpg")}
    lines += ["", "Batch " + f"{batches[-1]} against {batches[0]}, time per frame: "
              + ", ".join(f"{s} {v:.2f}x" for s, v in ratios.items()) + "."]
    write("batch", {"frames": frames + seed_frames, "width": width, "batches": list(batches), "pretrain": results,
                    "time_ratio": ratios}, "\n".join(lines))


SECTIONS: dict[str, Callable[[], None]] = {"mmd": bench_mmd, "maze": bench_maze, "urlb": bench_urlb,
                                           "agents": bench_agents, "stages": bench_stages, "batch": bench_batch}


# section -> (heading, what it measures)
PAGE_SECTIONS = {
    "mmd": ("MMD", "the kernel statistics of `mmd.py` against one bare URLB-size DDPG update (critic and actor "
                   "steps at batch and width 1024, no representation; the agents' whole updates are under Agents)"),
    "maze": ("Maze", "the batched dynamics of `maze_env.step_batch`"),
    "urlb": ("URLB environments", "the simulator alone, random actions"),
    "agents": ("Agents", "one update of every script at the maze and URLB sizes, and whole pretraining loops"),
    "stages": ("Reduced URLB stages", "walker pretraining at the reduced URLB study's width, two runs side by side"),
    "batch": ("The paper's batch at reduced width", "quadruped pretraining of HUSD and CIC at width 256, batch 256 "
                                                     "against 1024"),
}


def benchmarks_page() -> str:
    """docs/benchmarks.md: every section's committed table under its heading, nothing typed by hand."""
    lines = ["# Benchmarks", "",
             "Generated by `python -m tools.bench` (or `python -m tools.bench --docs`) from "
             "`results/bench/<section>.md`; "
             "each table says how it was measured and the machine's speed at the time (a float32 1024^3 "
             "matrix product in GFLOP/s). Timings are medians of interleaved calls; ratios are taken between "
             "medians of one run. Each section's `.json` records its machine (`machine`: the Python, torch and "
             "numpy versions, the threads, the CPU); the line under each table names the CPU it records.", ""]
    for name, (heading, what) in PAGE_SECTIONS.items():
        path = OUT_DIR / f"{name}.md"
        body = path.read_text().strip() if path.exists() else "Not run yet."
        lines += [f"## {heading}", "", f"`python -m tools.bench {name}`: {what} (`results/bench/{name}.json`).", "",
                  body, ""]
        if path.exists() and path.with_suffix(".json").exists():
            lines += [machine_line(json.loads(path.with_suffix(".json").read_text())["machine"]), ""]
    return "\n".join(lines)


@dataclass
class Args:
    sections: tyro.conf.Positional[tuple[str, ...]] = ()
    """the sections to run, in order (none: every one)"""
    docs: bool = False
    """rebuild docs/benchmarks.md from the committed tables only; run nothing"""


def main(a: Args) -> None:
    if a.docs:
        if a.sections:
            sys.exit("error: --docs rebuilds the page only; name no section with it")
        DOCS_PAGE.write_text(benchmarks_page())
        return
    unknown = [n for n in a.sections if n not in SECTIONS]
    if unknown:
        sys.exit(f"error: unknown bench section(s) {unknown}; allowed: {', '.join(SECTIONS)}")
    torch.set_num_threads(min(2, torch.get_num_threads()))
    for name in a.sections or list(SECTIONS):
        print(f"## bench: {name}")
        SECTIONS[name]()
        DOCS_PAGE.write_text(benchmarks_page())


if __name__ == "__main__":
    main(tyro.cli(Args, prog="python -m tools.bench", config=(tyro.conf.FlagCreatePairsOff,)))
