"""How much of HUSD's per-sample MMD reward is signal: the estimator's noise measured on the batches a
pretraining run sees, from its snapshot, with no training.

    python -m tools.mmd_noise --out results/mmd_noise \\
        --snapshots results/urlb_reduced/pretrain/quadruped/husd_ddpg_lam1000/seed*/snapshot_250000.pt

For each snapshot (any script's: HUSD's, or CIC's as the lambda = 0 reference) it rolls out the snapshot's
policy as pretraining does (exploration noise, a new random skill at every episode start and every
`update_skill_every_step` steps), then draws replay batches as pretraining draws them: rows uniform over a
buffer of the run's size (`--buffer-frames`, default the snapshot's frame count), whose skill segments are
those of the rollouts. A row's state is g(s'), the snapshot's CIC state network on the n-step next
observation, normalised, as in `husd_ddpg.Agent.intrinsic_reward`; skills are scaled as there. On each
batch it computes both estimators of MMD^2(p(s, z), p(s) p(z)):

- `incomplete`: the paper's (`mmd.skill_mmd_reward`), each sample paired with the skill z' of an
  independent draw of rows; computed with two independent z' draws;
- `hsic`: the batch's own product of marginals (`mmd.skill_hsic_reward`), no z' draw;

and reports per snapshot: the within-batch std of the per-sample reward; its reliability (the correlation
of two estimates of each sample's reward: from two z' draws, and from two batches that share half their
rows); the share of the variance due to the z' draw; the same with the skills shuffled across the batch
(the null); the batch statistic against its permutation null (z-score, p-value); the reward of samples
with and without a same-segment partner in the batch and the number of such pairs; and the ratio
std(lambda r_mmd) / std(r_entropy) at the run's lambda with either estimator.

Buffer structure: the batch's same-segment pairs are those of a real buffer of `--buffer-frames` rows
(each distinct virtual segment of a batch maps to a distinct rollout segment at the same place in its
episode). Distinct virtual episodes map to distinct rollout episodes while the pool lasts; beyond it two
virtual episodes can share a rollout episode (never a segment); the JSON gives the fraction of
same-episode, different-segment pairs that this kept. The rollouts use the snapshot's final policy, where
a real buffer holds the whole run's.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
import tyro

import husd_ddpg
import mmd
from tools import urlb_skills


@dataclass
class Args:
    snapshots: list[str] = field(default_factory=list)
    """pretraining snapshots (snapshot_<frames>.pt, URLB or maze) of a script with CIC's networks (HUSD, CIC)"""
    out: str = "results/mmd_noise"
    """folder of noise.json and noise.md"""
    batches: int = 64
    """replay batches per snapshot"""
    permutations: int = 100
    """skill permutations per batch for the batch statistic's null"""
    pool_episodes: int = 40
    """rollout episodes per snapshot (the segments batches are drawn from; the maze, one skill per episode, needs
    about 3 x the batch size)"""
    buffer_frames: int | None = None
    """rows in the replay buffer batches are drawn from (default: the snapshot's frame count)"""
    seed: int = 0
    """seed of the rollouts, the batches and the permutations"""
    pair_buffers: list[int] = field(default_factory=lambda: [50_000, 250_000, 1_000_000, 2_000_000])
    """buffer sizes (rows) at which the expected same-segment pairs per batch are tabulated"""
    render: bool = False
    """measure nothing: rewrite OUT/noise.md and the summary from OUT/noise.json (its snapshots and settings)"""


MMD_DEFAULTS = husd_ddpg.Args()


def setting(args) -> dict:
    """The MMD's settings of a snapshot's run (CIC's, which has none: HUSD's defaults, lambda 0)."""
    return {"bandwidths": tuple(getattr(args, "mmd_bandwidths", MMD_DEFAULTS.mmd_bandwidths)),
            "R": min(getattr(args, "mmd_r", MMD_DEFAULTS.mmd_r), args.batch_size // 2 - 1),
            "lambda": float(getattr(args, "mmd_lambda", 0.0) or 0.0),
            "estimator": getattr(args, "mmd_estimator", "incomplete"),
            "skill_scale": husd_ddpg.raw_skill_scale(args)}


@torch.no_grad()
def rollout_pool(mod, args, agent, env, episodes: int, seed: int) -> dict:
    """Next observations (n-step), skills and segment ids of `episodes` exploring rollouts."""
    rng = np.random.default_rng(seed)
    gen = torch.Generator().manual_seed(seed)
    T = env.max_episode_steps
    n = args.nstep
    obs_all, skills = [], []
    for e in range(episodes):
        obs, _ = env.reset(seed=seed * 100_003 + e)
        ep_obs, ep_skill, skill = [obs], [], None
        for t in range(T):
            skill = mod.skill_for_step(args, rng, skill, t, T)
            obs, *_ = env.step(agent.act(obs, skill, gen, True))
            ep_obs.append(obs)
            ep_skill.append(skill)
        ep_obs = np.asarray(ep_obs, dtype=np.float32)
        nxt = ep_obs[np.minimum(np.arange(T) + n, T)]  # the n-step next observation, cut at the episode's end
        obs_all.append(nxt)
        skills.append(np.asarray(ep_skill, dtype=np.float32))
    return {"next_obs": np.stack(obs_all), "skill": np.stack(skills), "T": T,
            "seg_len": args.update_skill_every_step}


def draw_rows(pool: dict, buffer_frames: int, B: int,
              rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """(episode, step) in the pool of B rows drawn uniformly from a virtual buffer of `buffer_frames` rows,
    the rows' virtual segment ids, and how much same-episode structure the mapping kept."""
    T, L, P = pool["T"], pool["seg_len"], pool["next_obs"].shape[0]
    virt_eps = max(1, buffer_frames // T)
    rows = rng.integers(0, virt_eps * T, size=B)
    v_ep, step = rows // T, rows % T
    seg_in_ep = step // L
    uniq = np.unique(v_ep)
    perm = rng.permutation(P)
    real_of = {}
    used = {}  # real episode -> set of segment indices already taken
    for k, e in enumerate(uniq):
        if k < P:
            real_of[e] = perm[k]
            used.setdefault(perm[k], set()).update(seg_in_ep[v_ep == e].tolist())
    ep = np.empty(B, dtype=np.int64)
    # beyond the pool: each (virtual episode, segment) goes to a rollout episode whose segment is still free
    spill = {}
    for i in range(B):
        if v_ep[i] in real_of:
            ep[i] = real_of[v_ep[i]]
            continue
        key = (v_ep[i], seg_in_ep[i])
        if key not in spill:
            for r in rng.permutation(P):
                if seg_in_ep[i] not in used.setdefault(r, set()):
                    used[r].add(seg_in_ep[i])
                    spill[key] = r
                    break
            else:
                raise ValueError("the rollout pool is too small for this batch: raise --pool-episodes")
        ep[i] = spill[key]
    vseg = v_ep * (T // L + 1) + seg_in_ep
    same_ep = (v_ep[:, None] == v_ep[None, :]) & (vseg[:, None] != vseg[None, :])
    kept = same_ep & (ep[:, None] == ep[None, :])
    iu = np.triu_indices(B, 1)
    info = {"same_episode_pairs": int(same_ep[iu].sum()), "same_episode_pairs_kept": int(kept[iu].sum())}
    return ep, step, vseg, info


def features(agent, scale: float, pool: dict, ep: np.ndarray, step: np.ndarray) -> tuple[torch.Tensor, torch.Tensor,
                                                                                           torch.Tensor]:
    """(normalised g(s'), g(s'), scaled skills) of the rows."""
    nxt = torch.as_tensor(pool["next_obs"][ep, step])
    with torch.no_grad():
        g = agent.cic.state_net(nxt)
    return F.normalize(g, dim=1), g, torch.as_tensor(pool["skill"][ep, step]) * scale


def corr(a: torch.Tensor, b: torch.Tensor) -> float:
    a, b = a - a.mean(), b - b.mean()
    d = float(a.norm() * b.norm())
    return float((a * b).sum()) / d if d > 0 else float("nan")


def batch_stats(feat, z, zpa, zpb, bw, R) -> dict:
    ra = mmd.skill_mmd_reward(feat, z, zpa, bw, R)
    rb = mmd.skill_mmd_reward(feat, z, zpb, bw, R)
    h = mmd.skill_hsic_reward(feat, z, bw)
    total = 0.5 * (ra.var() + rb.var())
    return {"incomplete": {"std": float(ra.std()), "reliability_zprime": corr(ra, rb),
                           "zprime_share": float(((ra - rb) ** 2 / 2).mean() / total) if total > 0 else float("nan"),
                           "mean": float(ra.mean())},
            "hsic": {"std": float(h.std()), "mean": float(h.mean())}, "_r": (ra, h)}


def perm_test(feat, z, zp, bw, R, n: int, gen: torch.Generator) -> dict:
    """The batch statistic of each estimator against its null of skills permuted within the batch."""
    obs = {"incomplete": float(mmd.skill_mmd_reward(feat, z, zp, bw, R).mean()),
           "hsic": float(mmd.skill_hsic_reward(feat, z, bw).mean())}
    null = {"incomplete": [], "hsic": []}
    for _ in range(n):
        p = torch.randperm(z.shape[0], generator=gen)
        null["incomplete"].append(float(mmd.skill_mmd_reward(feat, z[p], zp, bw, R).mean()))
        null["hsic"].append(float(mmd.skill_hsic_reward(feat, z[p], bw).mean()))
    out = {}
    for k, v in null.items():
        v = np.array(v)
        out[k] = {"z": (obs[k] - v.mean()) / v.std(ddof=1) if v.std() > 0 else float("nan"),
                  "p": (1 + (v >= obs[k]).sum()) / (n + 1)}
    return out


def analyse(path: Path, a: Args) -> dict:
    mod, args, agent, snap = urlb_skills.load_agent(path, urlb_only=False)
    if "cic" not in snap:
        raise ValueError(f"{path}: the snapshot has no CIC networks (HUSD's and CIC's have); its MMD features "
                         "cannot be computed")
    agent.cic.load_state_dict(snap["cic"])
    agent.rms.load_state_dict(snap["rms"])
    st = setting(args)
    bw = torch.tensor(st["bandwidths"], dtype=torch.float32)
    B, R = args.batch_size, st["R"]
    buffer = a.buffer_frames or int(snap["frame"])
    env = mod.make_env(args, a.seed)
    pool = rollout_pool(mod, args, agent, env, a.pool_episodes, a.seed)
    rng = np.random.default_rng(a.seed + 1)
    gen = torch.Generator().manual_seed(a.seed + 2)
    P, T = pool["next_obs"].shape[:2]

    def zprime(n):  # the skills of an independent draw of rows: uniform over the buffer's segments
        return torch.as_tensor(pool["skill"][rng.integers(0, P, n), rng.integers(0, T, n)]) * st["skill_scale"]

    acc = {k: [] for k in ("real", "null")}
    mates = {"incomplete": [], "hsic": []}
    partner = {"with": {"incomplete": [], "hsic": []}, "without": {"incomplete": [], "hsic": []}}
    pairs, ep_pairs, ep_kept, perm = [], 0, 0, []
    ratio = {"incomplete": [], "hsic": []}
    for b in range(a.batches):
        ep, step, vseg, info = draw_rows(pool, buffer, B, rng)
        ep_pairs += info["same_episode_pairs"]
        ep_kept += info["same_episode_pairs_kept"]
        feat, g, z = features(agent, st["skill_scale"], pool, ep, step)
        zpa, zpb = zprime(B), zprime(B)
        real = batch_stats(feat, z, zpa, zpb, bw, R)
        acc["real"].append(real)
        shuffled = z[torch.randperm(B, generator=gen)]
        acc["null"].append(batch_stats(feat, shuffled, zpa, zpb, bw, R))
        # same-segment partners
        same = vseg[:, None] == vseg[None, :]
        np.fill_diagonal(same, False)
        pairs.append(int(same.sum()) // 2)
        has = torch.as_tensor(same.any(1))
        for name, r in zip(("incomplete", "hsic"), real["_r"], strict=True):
            if has.any():
                partner["with"][name].append(r[has].cpu().numpy())
            partner["without"][name].append(r[~has].cpu().numpy())
        # reliability across batch-mates: half the rows kept, the other half redrawn
        ep2, step2, _, _ = draw_rows(pool, buffer, B, rng)
        half = B // 2
        ep2[:half], step2[:half] = ep[:half], step[:half]
        zpa2 = zpa.clone()
        zpa2[half:] = zprime(B - half)
        order = rng.permutation(B)  # a new random order: the kept rows get new neighbours on the design's cycle
        feat2, _, z2 = features(agent, st["skill_scale"], pool, ep2[order], step2[order])
        zpa2 = zpa2[torch.as_tensor(order)]
        back = np.argsort(order)[:half]  # where the kept rows went
        r1 = real["_r"]
        r2 = (mmd.skill_mmd_reward(feat2, z2, zpa2, bw, R), mmd.skill_hsic_reward(feat2, z2, bw))
        for name, x1, x2 in zip(("incomplete", "hsic"), r1, r2, strict=True):
            mates[name].append(corr(x1[:half], x2[torch.as_tensor(back)]))
        # the share at the run's lambda (lambda 0: the run's lambda is taken as 1 to give the ratio's scale)
        r_ent = mmd.particle_entropy_reward(g, g, args.knn_k, agent.rms if args.knn_rms else None, args.knn_clip)
        lam = st["lambda"] or 1.0
        for name, r in zip(("incomplete", "hsic"), r1, strict=True):
            ratio[name].append(float(lam * r.std() / r_ent.std()))
        if b < max(1, a.batches // 2):
            perm.append(perm_test(feat, z, zpa, bw, R, a.permutations, gen))

    def mean_of(rows, est, key):
        return float(np.nanmean([r[est][key] for r in rows]))

    res = {"snapshot": str(path), "exp_name": snap["exp_name"], "domain": snap["domain"],
           "frame": int(snap["frame"]), "seed": int(args.seed), "batch_size": B, "buffer_frames": buffer,
           "pool_episodes": a.pool_episodes, "lambda": st["lambda"], "trained_estimator": st["estimator"],
           "same_segment_pairs_per_batch": float(np.mean(pairs)),
           "same_segment_pairs_expected": B * (B - 1) / 2 / (buffer / args.update_skill_every_step),
           "same_episode_pairs_kept": ep_kept / ep_pairs if ep_pairs else 1.0, "estimators": {}}
    for est in ("incomplete", "hsic"):
        row = {"std": mean_of(acc["real"], est, "std"), "null_std": mean_of(acc["null"], est, "std"),
               "batch_mean": mean_of(acc["real"], est, "mean"), "null_batch_mean": mean_of(acc["null"], est, "mean"),
               "reliability_batchmates": float(np.nanmean(mates[est])),
               "perm_z": float(np.nanmean([p[est]["z"] for p in perm])),
               "perm_reject_005": float(np.mean([p[est]["p"] <= 0.05 for p in perm])),
               "reward_with_partner": float(np.concatenate(partner["with"][est]).mean())
               if partner["with"][est] else float("nan"),
               "reward_without_partner": float(np.concatenate(partner["without"][est]).mean()),
               "ratio_at_run_lambda": float(np.mean(ratio[est]))}
        if est == "incomplete":
            row["reliability_zprime"] = mean_of(acc["real"], est, "reliability_zprime")
            row["null_reliability_zprime"] = mean_of(acc["null"], est, "reliability_zprime")
            row["zprime_share"] = mean_of(acc["real"], est, "zprime_share")
            row["null_zprime_share"] = mean_of(acc["null"], est, "zprime_share")
        else:
            row["reliability_zprime"] = 1.0  # no z' draw: two draws give the same reward
        res["estimators"][est] = row
    return res


SUMMARY_KEYS = ("std", "null_std", "reliability_zprime", "reliability_batchmates", "zprime_share", "perm_z",
                "perm_reject_005", "reward_with_partner", "reward_without_partner", "ratio_at_run_lambda")


def summarise(rows: list[dict]) -> list[dict]:
    """Per row of the study (exp_name, domain, lambda, frame) and estimator: the mean over its seeds."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["exp_name"], r["domain"], r["lambda"], r["frame"]), []).append(r)
    out = []
    for (name, domain, lam, frame), rs in groups.items():
        for est in ("incomplete", "hsic"):
            e = [r["estimators"][est] for r in rs]
            out.append({"exp_name": name, "domain": domain, "lambda": lam, "frame": frame, "estimator": est,
                        "seeds": sorted(r["seed"] for r in rs),
                        **{k: float(np.mean([x[k] for x in e])) for k in SUMMARY_KEYS if k in e[0]}})
    return out


def summary_table(summary: list[dict]) -> list[str]:
    lines = ["| run | domain | lambda | frames | seeds | estimator | std of r_mmd | null std | "
             "reliability (z' draws) | reliability (batch-mates) | z' share of variance | batch statistic z | "
             "reward with / without a same-segment partner |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for g in summary:
        share = f"{g['zprime_share']:.2f}" if "zprime_share" in g else "0"
        lines.append(f"| {g['exp_name']} | {g['domain']} | {g['lambda']:g} | {g['frame']:,} | "
                     f"{', '.join(map(str, g['seeds']))} | {g['estimator']} | {g['std']:.3g} | {g['null_std']:.3g} | "
                     f"{g['reliability_zprime']:.2f} | {g['reliability_batchmates']:.2f} | {share} | "
                     f"{g['perm_z']:.1f} | {g['reward_with_partner']:.2g} / {g['reward_without_partner']:.2g} |")
    return lines


def command(a: Args) -> str:
    """The command line that gives these outputs: the snapshots and every option away from its default."""
    default = Args()
    opts = [f"--{f.name.replace('_', '-')} {' '.join(map(str, v)) if isinstance(v, list) else v}"
            for f in dataclasses.fields(Args) if f.name not in ("snapshots", "render")
            and (v := getattr(a, f.name)) != getattr(default, f.name)]
    return " ".join(["python -m tools.mmd_noise", *opts, "--snapshots", *a.snapshots])


def markdown(rows: list[dict], a: Args) -> str:
    lines = ["# HUSD's per-sample MMD reward: signal and estimator noise", "",
             f"Generated by `{command(a)}`", "",
             f"{a.batches} replay batches per snapshot from {a.pool_episodes} exploring rollouts, rows uniform over a "
             "buffer of the snapshot's frame count; permutation nulls on half of them with "
             f"{a.permutations} skill permutations each.", "",
             "Mean over each row's seeds:", "", *summary_table(summarise(rows)), "", "Per snapshot:", "",
             "| run | domain | lambda | estimator | std of r_mmd | null std | reliability (z' draws) | "
             "reliability (batch-mates) | z' share of variance | batch statistic z vs permutation null | "
             "reject at 0.05 | reward with / without a same-segment partner | lambda std(r_mmd) / std(r_entropy) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        name = f"{r['exp_name']} seed {r['seed']}"
        for est, e in r["estimators"].items():
            share = f"{e['zprime_share']:.2f}" if "zprime_share" in e else "0"
            lines.append(f"| {name} | {r['domain']} | {r['lambda']:g} | {est} | {e['std']:.3g} | "
                         f"{e['null_std']:.3g} | {e['reliability_zprime']:.2f} | {e['reliability_batchmates']:.2f} | "
                         f"{share} | {e['perm_z']:.2f} | {e['perm_reject_005']:.2f} | "
                         f"{e['reward_with_partner']:.3g} / {e['reward_without_partner']:.3g} | "
                         f"{e['ratio_at_run_lambda']:.3g} |")
    lines += ["", "Same-segment pairs per batch (measured; expected B(B-1)/2 / segments):", "",
              "| run | batch | buffer rows | same-segment pairs per batch | expected | same-episode pairs kept |",
              "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['exp_name']} seed {r['seed']} ({r['domain']}) | {r['batch_size']} | "
                     f"{r['buffer_frames']:,} | {r['same_segment_pairs_per_batch']:.1f} | "
                     f"{r['same_segment_pairs_expected']:.1f} | {r['same_episode_pairs_kept']:.2f} |")
    lines += ["", "Expected same-segment pairs per batch at other buffer sizes (50-step segments):", "",
              "| buffer rows | batch 256 | batch 1024 |", "|---|---|---|"]
    for n in a.pair_buffers:
        lines.append(f"| {n:,} | {256 * 255 / 2 / (n / 50):.1f} | {1024 * 1023 / 2 / (n / 50):.1f} |")
    return "\n".join(lines) + "\n"


def main(a: Args) -> list[dict]:
    if not a.snapshots and not a.render:
        raise ValueError("--snapshots: give at least one pretraining snapshot (or --render to rewrite noise.md)")
    if a.batches < 2 or a.permutations < 2 or a.pool_episodes < 2:
        raise ValueError("--batches, --permutations and --pool-episodes must be >= 2")
    out = Path(a.out)
    if a.render:
        data = json.loads((out / "noise.json").read_text())
        a = Args(**{**data["settings"], "snapshots": [r["snapshot"] for r in data["runs"]], "out": a.out})
        rows = data["runs"]
        (out / "noise.json").write_text(json.dumps({**data, "summary": summarise(rows)}, indent=1) + "\n")
        (out / "noise.md").write_text(markdown(rows, a))
        return rows
    torch.set_num_threads(1)
    rows = []
    for s in a.snapshots:
        print(f"{s} ...", file=sys.stderr, flush=True)
        rows.append(analyse(Path(s), a))
    out.mkdir(parents=True, exist_ok=True)
    settings = {k: v for k, v in vars(a).items() if k not in ("snapshots", "render")}
    (out / "noise.json").write_text(json.dumps({"settings": settings, "runs": rows, "summary": summarise(rows)},
                                               indent=1) + "\n")
    (out / "noise.md").write_text(markdown(rows, a))
    return rows


if __name__ == "__main__":
    try:
        main(tyro.cli(Args, prog="python -m tools.mmd_noise"))
    except (ValueError, FileNotFoundError) as e:
        sys.exit(f"error: {e}")
