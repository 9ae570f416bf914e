"""How much the kNN particle-entropy reward moves between `mmd.particle_entropy_reward`'s distances (the expanded
square |x|^2 + |y|^2 - 2 x.y in float32, `mmd.sq_dists`) and the norm of the differences that CIC's and URLB's code
take (`torch.norm(x - y)` in float32), on the feature batches of trained pretraining snapshots; and how far from
the origin the features would have to sit for the difference to matter.

    python results/knn_precision/measure.py \\
        --snapshots runs/urlb_pilot/pretrain/walker/husd_ddpg_lam{15,1000,10000}_raw/seed0/snapshot_50000.pt \\
        --out results/knn_precision

Per snapshot: the walker rolled with the snapshot's actor as pretraining acts (exploration noise, a new
U[0,1]^64 skill every 50 steps, seeded), `--steps` observations; `--batches` random batches of them at the
run's batch size and at URLB's 1024, each through the snapshot's `state_net` (g(s'), as the reward sees it),
then the reward with the snapshot's running statistic (each batch from the same copy), k, clip as the run.
Three distance computations: ours, the direct float32 norm (CIC/URLB), and the expanded square in float64 (the
reference). The offset sweep adds c * u (u a unit vector; every distance is unchanged in exact arithmetic) to
one batch's features and finds where ours first moves a row's reward by more than 1% of the batch's reward
spread (its standard deviation). Writes OUT/knn_precision.json and OUT/knn_precision.md.
"""

from __future__ import annotations

import copy
import hashlib
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import tyro

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

import mmd  # noqa: E402
import urlb_env  # noqa: E402
from tools import urlb_skills  # noqa: E402


@dataclass
class Args:
    snapshots: list[str] = field(default_factory=list)
    """pretraining snapshots of CIC's representation (cic_ddpg.py or husd_ddpg.py) on walker"""
    out: str = "results/knn_precision"
    """where knn_precision.json and .md go"""
    steps: int = 5_000
    """environment steps of the rollout the batches are drawn from"""
    batches: int = 30
    """batches per batch size"""
    seed: int = 0
    """seed of the rollout, its skills and noise, and the batch draws"""


def direct_knn(x: torch.Tensor, k: int) -> torch.Tensor:
    """(B, k) the k smallest ||x_i - x_j|| (the row itself included), as CIC's `torch.norm` of the differences
    in float32, computed in row blocks (CIC's code builds the (B, B, d) difference tensor at once)."""
    out = [torch.topk((x[i:i + 128, None, :] - x[None, :, :]).norm(dim=-1), k, dim=1, largest=False).values
           for i in range(0, len(x), 128)]
    return torch.cat(out)


def reward_from_knn(knn: torch.Tensor, normaliser: mmd.RunningMeanStd, clip: float) -> torch.Tensor:
    """The rest of `mmd.particle_entropy_reward` (no minus_mean), on given kNN distances."""
    normaliser.update(knn.reshape(-1))
    knn = knn / normaliser.var.to(knn.dtype)
    return torch.log1p((knn - clip).clamp_min(0.0).mean(1))


def three_rewards(g: torch.Tensor, rms: mmd.RunningMeanStd, k: int, clip: float,
                  direct32: bool = True) -> dict[str, torch.Tensor]:
    """The reward of each row of g: ours, CIC's direct float32 distances (if `direct32`), the float64 reference;
    and the kNN distances of ours and of the reference. The reference is the expanded square in float64 (its
    error, about 1e-16 |x|^2, is a billionth of float32's: exact for every feature norm measured here)."""
    ours = mmd.particle_entropy_reward(g, g, k, copy.deepcopy(rms), clip)
    ours_knn = torch.topk(mmd.sq_dists(g, g), k, dim=1, largest=False).values.sqrt()
    g64 = g.double()
    ref_knn = torch.topk(mmd.sq_dists(g64, g64), k, dim=1, largest=False).values.sqrt()
    out = {"ours": ours.double(), "ref64": reward_from_knn(ref_knn, copy.deepcopy(rms), clip),
           "ours_knn": ours_knn.double(), "ref_knn": ref_knn}
    if direct32:
        out["direct32"] = reward_from_knn(direct_knn(g, k), copy.deepcopy(rms), clip).double()
    return out


@torch.no_grad()
def rollout(mod, args, agent, steps: int, seed: int) -> np.ndarray:
    """(steps, obs_dim) observations of the walker under the actor as pretraining acts (noise, skills)."""
    env = urlb_env.make_env(urlb_env.PRETRAIN_TASKS["walker"], seed=seed)
    rng, gen = np.random.default_rng(seed), torch.Generator().manual_seed(seed)
    obs, _ = env.reset(seed=seed)
    out, skill, t = [], None, 0
    for _ in range(steps):
        skill = mod.skill_for_step(args, rng, skill, t, env.max_episode_steps)
        obs, _, term, trunc, _ = env.step(agent.act(obs, skill, gen, explore_=True))
        out.append(obs)
        t += 1
        if term or trunc:
            obs, _ = env.reset()
            t = 0
    env.close()
    return np.asarray(out, dtype=np.float32)


def trained_by(snapshot: Path) -> str | None:
    """The commit that began the run (its config.json beside the snapshot), if there."""
    config = snapshot.parent / "config.json"
    return json.loads(config.read_text()).get("git_commit") if config.is_file() else None


@torch.no_grad()
def measure(path: Path, a: Args) -> dict:
    mod, args, agent, snap = urlb_skills.load_agent(path)
    if "cic" not in snap:
        raise ValueError(f"{path} holds no CIC representation (state_net): a cic_ddpg or husd_ddpg snapshot")
    agent.cic.load_state_dict(snap["cic"])
    rms = mmd.RunningMeanStd()
    rms.load_state_dict(snap["rms"])
    obs = torch.as_tensor(rollout(mod, args, agent, a.steps, a.seed))
    rng = np.random.default_rng(a.seed)
    result: dict = {"snapshot": str(path), "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
                    "exp_name": snap["exp_name"], "frame": snap["frame"], "git_commit": trained_by(path),
                    "hidden_dim": args.hidden_dim, "batch_size": args.batch_size, "knn_k": args.knn_k,
                    "knn_clip": args.knn_clip, "rms_var": float(rms.var), "rms_count": float(rms.count),
                    "mmd_lambda": getattr(args, "mmd_lambda", None), "by_batch_size": {}}
    for bs in sorted({args.batch_size, 1024}):
        rows = {"ours_vs_direct32": [], "ours_vs_ref64": [], "direct32_vs_ref64": [], "reward_std": [],
                "knn_rel_err": [], "feature_norm": [], "knn_dist": []}
        last = None
        for _ in range(a.batches):
            g = agent.cic.state_net(obs[rng.choice(len(obs), bs, replace=False)])
            r = three_rewards(g, rms, args.knn_k, args.knn_clip)
            rows["ours_vs_direct32"].append(float((r["ours"] - r["direct32"]).abs().max()))
            rows["ours_vs_ref64"].append(float((r["ours"] - r["ref64"]).abs().max()))
            rows["direct32_vs_ref64"].append(float((r["direct32"] - r["ref64"]).abs().max()))
            rows["reward_std"].append(float(r["ref64"].std()))
            nb = r["ref_knn"][:, 1:]  # the first neighbour is the row itself, 0 both ways
            rows["knn_rel_err"].append(float(((r["ours_knn"][:, 1:] - nb).abs() / nb).max()))
            rows["feature_norm"].append(float(g.norm(dim=1).median()))
            rows["knn_dist"].append(float(nb.median()))
            last = g
        result["by_batch_size"][bs] = {
            "batches": a.batches,
            "max_abs_reward_diff_ours_vs_direct32": max(rows["ours_vs_direct32"]),
            "max_abs_reward_diff_ours_vs_ref64": max(rows["ours_vs_ref64"]),
            "max_abs_reward_diff_direct32_vs_ref64": max(rows["direct32_vs_ref64"]),
            "reward_std_median": float(np.median(rows["reward_std"])),
            "max_knn_rel_err_ours": max(rows["knn_rel_err"]),
            "feature_norm_median": float(np.median(rows["feature_norm"])),
            "knn_dist_median": float(np.median(rows["knn_dist"])),
            "offset_sweep": offset_sweep(last, rms, args.knn_k, args.knn_clip)}
    return result


@torch.no_grad()
def offset_sweep(g: torch.Tensor, rms: mmd.RunningMeanStd, k: int, clip: float) -> dict:
    """The batch g moved by c * u: per offset, the largest change of a row's reward (ours against the float64
    reference) in units of the batch's reward standard deviation; and the first offset where it passes 1%."""
    u = torch.nn.functional.normalize(torch.ones(g.shape[1], dtype=torch.float64), dim=0)
    norm = float(g.norm(dim=1).median())
    points, first = [], None
    for c in [0.0, *np.geomspace(1.0, 1e5, 21)]:
        x = (g.double() + c * u).float()
        r = three_rewards(x, rms, k, clip, direct32=False)
        diff = float((r["ours"] - r["ref64"]).abs().max() / r["ref64"].std())
        points.append({"offset": float(c), "feature_norm_median": float(x.norm(dim=1).median()),
                       "max_abs_diff_over_reward_std": diff})
        if first is None and diff > 0.01:
            first = points[-1]
    return {"feature_norm_median_at_0": norm, "points": points, "first_over_1pct": first}


def table(results: list[dict]) -> str:
    lines = ["| snapshot | batch | feature norm (median) | kNN distance (median) | reward std | max \\|ours - direct "
             "float32\\| | max \\|ours - float64\\| | max \\|direct float32 - float64\\| | feature norm where ours "
             "moves a reward by 1% of the std |", "|---|---|---|---|---|---|---|---|---|"]
    for res in results:
        name = f"{res['exp_name']}, {res['frame']:,} frames"
        for bs, b in res["by_batch_size"].items():
            first = b["offset_sweep"]["first_over_1pct"]
            at = first["feature_norm_median"] if first else None
            where = f"{at:,.0f} ({at / b['feature_norm_median']:,.0f}x)" if first else "beyond the sweep"
            lines.append(f"| {name} | {bs} | {b['feature_norm_median']:.2f} | {b['knn_dist_median']:.3f} | "
                         f"{b['reward_std_median']:.3f} | {b['max_abs_reward_diff_ours_vs_direct32']:.1e} | "
                         f"{b['max_abs_reward_diff_ours_vs_ref64']:.1e} | "
                         f"{b['max_abs_reward_diff_direct32_vs_ref64']:.1e} | {where} |")
    return "\n".join(lines)


def main(a: Args) -> list[dict]:
    if not a.snapshots:
        raise ValueError("--snapshots: give at least one pretraining snapshot")
    torch.set_num_threads(1)
    results = [measure(Path(p), a) for p in a.snapshots]
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "knn_precision.json").write_text(json.dumps({"steps": a.steps, "seed": a.seed, "results": results},
                                                       indent=1) + "\n")
    text = "\n".join([
        "# kNN distances: the expanded square against the norm of the differences", "",
        "Written by `python results/knn_precision/measure.py` (its docstring gives the command and the method); "
        "numbers in `knn_precision.json`. Rewards are the particle-entropy reward of each row of a batch (log "
        f"scale, as the critic sees it before lambda's term); {a.batches} batches per row of the table, from "
        f"{a.steps:,} walker steps per snapshot.", "", table(results), ""])
    (out / "knn_precision.md").write_text(text)
    print(text)
    return results


if __name__ == "__main__":
    try:
        main(tyro.cli(Args))
    except (ValueError, OSError) as e:
        sys.exit(f"error: {e}")
