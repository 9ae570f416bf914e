"""What pretraining learnt, as pictures (the paper's Figs. 5-7): from one pretraining snapshot, a strip of
frames of 8 skills (APT has none: 8 rollouts of its one policy from random initial states) and one short
animated GIF of them side by side.

    python -m tools.urlb_skills --snapshot runs/urlb/pretrain/walker/husd_ddpg/seed0/snapshot_2000000.pt \\
        --out results/urlb_reduced

Writes OUT/skills_<domain>_<exp_name>.png (a row per skill, a column per time step) and
OUT/skills_<domain>_<exp_name>.gif (one exp_name pretrains on several domains).
Each skill acts deterministically (the actor's mean) from the domain's random initial state. Skills:
one-hot methods (BeCL) show their first 8 skills, continuous ones (HUSD, CIC: U[0,1]^d) 8 seeded draws;
MOSS draws its explore-half skill and, from the switch on, the same values in the control half.
Rendering needs offscreen OpenGL (EGL or OSMesa); without it the command stops with a one-line error.
"""

from __future__ import annotations

import dataclasses
import importlib
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import tyro

import urlb_env


@dataclass
class Args:
    snapshot: str
    """a pretraining snapshot (snapshot_<frames>.pt) of any algorithm script"""
    out: str = "results/urlb_skills"
    """where the picture and the GIF go"""
    num_skills: int = 8
    """skills (rows) to show"""
    steps: int = 250
    """environment steps per rollout"""
    columns: int = 8
    """frames per skill in the strip, evenly spaced over the rollout"""
    size: int = 96
    """rendered frame size in pixels"""
    seed: int = 0
    """seed of the skill draws and of the environment's initial states"""


SCRIPTS = ("husd_ddpg", "cic_ddpg", "apt_ddpg", "becl_ddpg", "moss_ddpg")


def script_of(exp_name: str) -> str:
    """The script (module) that trained a row: its exp_name, or the script's name plus a suffix that names a
    setting (tools/sweep.py --exp-name-suffix: husd_ddpg_lam100 was trained by husd_ddpg.py)."""
    for stem in SCRIPTS:
        if exp_name == stem or exp_name.startswith(stem + "_"):
            return stem
    raise ValueError(f"exp_name {exp_name!r} names none of the scripts {', '.join(SCRIPTS)} (nor one with a suffix)")


def load_agent(path: Path, urlb_only: bool = True):
    """(module, args, agent, snapshot) of the snapshot's algorithm, its actor loaded; `urlb_only=False` also
    takes a maze snapshot."""
    if not path.is_file():
        raise FileNotFoundError(f"no snapshot at {path}")
    snap = torch.load(path, map_location="cpu", weights_only=False)
    if not isinstance(snap, dict) or "actor" not in snap or "exp_name" not in snap:
        raise ValueError(f"{path} is not a snapshot written by the algorithm scripts")
    if urlb_only and snap["domain"] not in urlb_env.DOMAINS:
        raise ValueError(f"{path} was pretrained on {snap['domain']!r}, not a URLB domain; the maze writes its own "
                         "skills.png")
    mod = importlib.import_module(script_of(snap["exp_name"]))
    init = {f.name for f in dataclasses.fields(mod.Args) if f.init}
    args = mod.Args(**{k: v for k, v in snap["args"].items() if k in init})
    for f in dataclasses.fields(mod.Args):
        if not f.init and f.name in snap["args"]:
            setattr(args, f.name, snap["args"][f.name])
    agent = mod.Agent(args, snap["obs_dim"], snap["act_dim"], torch.device("cpu"))
    agent.actor.load_state_dict(snap["actor"])
    return mod, args, agent, snap


def skills_of(mod, args, n: int, rng: np.random.Generator) -> np.ndarray:
    if args.skill_dim == 0:
        return np.zeros((n, 0), dtype=np.float32)
    if args.skill_type == "onehot" and not hasattr(mod, "is_control"):
        return np.eye(args.skill_dim, dtype=np.float32)[np.arange(n) % args.skill_dim]
    return np.stack([mod.sample_skill(args, rng) for _ in range(n)])


@torch.no_grad()
def rollouts(mod, args, agent, skills: np.ndarray, env, steps: int, seed: int) -> np.ndarray:
    """(len(skills), steps + 1, H, W, 3) frames of each skill's deterministic rollout."""
    movie = []
    T = env.max_episode_steps
    for i, z in enumerate(skills):
        obs, _ = env.reset(seed=seed + i)
        frames = [env.render()]
        for t in range(steps):
            zt = np.roll(z, args.skill_dim // 2) if hasattr(mod, "is_control") and mod.is_control(args, t, T) else z
            obs, *_ = env.step(agent.act(obs, zt, None, explore_=False))
            frames.append(env.render())
        movie.append(frames)
    return np.array(movie)


def main(a: Args) -> dict:
    if a.num_skills < 1 or a.steps < 1 or a.columns < 1 or a.size < 16:
        raise ValueError("--num-skills, --steps and --columns must be >= 1 and --size >= 16")
    mod, args, agent, snap = load_agent(Path(a.snapshot))
    env = urlb_env.make_env(urlb_env.PRETRAIN_TASKS[snap["domain"]], seed=a.seed)
    env.render_size = a.size
    env.render()  # no OpenGL: fail now, with urlb_env's message
    rng = np.random.default_rng(a.seed)
    skills = skills_of(mod, args, a.num_skills, rng)
    keep = sorted({int(round(x)) for x in np.linspace(0, a.steps, a.columns)})
    movie = rollouts(mod, args, agent, skills, env, a.steps, a.seed)
    strip = movie[:, keep]
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    name = snap["exp_name"]
    stem = f"skills_{snap['domain']}_{name}"

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows, cols = strip.shape[:2]
    fig, axes = plt.subplots(rows, cols, figsize=(1.3 * cols, 1.3 * rows + 0.8), squeeze=False)
    for r in range(rows):
        for c in range(cols):
            ax = axes[r][c]
            ax.imshow(strip[r, c])
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(f"t = {keep[c]}", fontsize=7)
            if c == 0:
                ax.set_ylabel(f"{'rollout' if args.skill_dim == 0 else 'skill'} {r}", fontsize=7)
    what = "rollouts of the one policy (no skills)" if args.skill_dim == 0 else "skills (rows)"
    fig.suptitle(f"{name}, {snap['domain']}, snapshot at {snap['frame']:,} frames: {rows} {what}, deterministic "
                 f"actions, frames over {a.steps} steps", fontsize=8)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    png = out / f"{stem}.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)

    from PIL import Image

    per_row = min(4, len(movie))
    tiles = []
    for t in range(0, movie.shape[1], 2):
        row_imgs = [np.concatenate(list(movie[i:i + per_row, t]), 1) for i in range(0, len(movie), per_row)]
        width = max(x.shape[1] for x in row_imgs)
        row_imgs = [np.pad(x, ((0, 0), (0, width - x.shape[1]), (0, 0))) for x in row_imgs]
        tiles.append(Image.fromarray(np.concatenate(row_imgs, 0)))
    # one 64-colour palette for the whole clip (from its first, middle and last frames), no dithering: a
    # per-frame palette with dithering made HUSD's 8-skill walker GIF 3.3x larger (4.9 MB against 1.5 MB)
    picks = [tiles[0], tiles[len(tiles) // 2], tiles[-1]]
    sample = Image.fromarray(np.concatenate([np.asarray(x) for x in picks], 0))
    palette = sample.quantize(colors=64, dither=Image.Dither.NONE)
    tiles = [x.quantize(palette=palette, dither=Image.Dither.NONE) for x in tiles]
    gif = out / f"{stem}.gif"
    tiles[0].save(gif, save_all=True, append_images=tiles[1:], duration=66, loop=0, optimize=True)
    env.close()
    print(f"wrote {png} and {gif}")
    return {"png": str(png), "gif": str(gif), "skills": skills.tolist(), "frames": keep}


if __name__ == "__main__":
    cli = tyro.cli(Args, prog="python -m tools.urlb_skills")
    try:
        main(cli)
    except (ValueError, OSError) as e:
        sys.exit(f"error: {e}")
