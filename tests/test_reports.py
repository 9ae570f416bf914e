"""The study and protocol tools: maze_report.py (metrics against brute force, the report end to end,
skip / resume / failure of the launcher), urlb_report.py (rliable aggregates against direct formulas,
every error path) and sweep.py (the grid, skipping, dependencies, a tiny sweep through submitit)."""

import json
import math
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from scipy.special import logsumexp
from scipy.stats import trim_mean

import husd_ddpg
import maze_env
import maze_report
import sweep
import urlb_env
import urlb_report


# ---------------------------------------------------------------------------------------------
# maze_report.py
# ---------------------------------------------------------------------------------------------
def clustered(K=10, M=20, spread=0.05, seed=0, layout="square_a"):
    """Trajectories whose final states sit in K well-separated free spots (one per skill)."""
    rng = np.random.default_rng(seed)
    lay = maze_env.get_layout(layout)
    spots = maze_env.random_walk(layout, K, 200, seed=seed + 100)[:, -1]
    tr = np.tile(lay.start, (K, M, 51, 1)).astype(np.float64)
    tr[:, :, -1] = spots[:, None] + rng.normal(0, spread, (K, M, 2))
    return tr


def test_kde_log_posterior_matches_double_loop():
    rng = np.random.default_rng(0)
    train, test, h = rng.normal(size=(3, 4, 2)), rng.normal(size=(5, 2)), 0.7

    def log_dens(x, pts):
        return logsumexp([-np.sum((x - p) ** 2) / (2 * h * h) for p in pts]) - math.log(len(pts)) - \
            math.log(2 * math.pi * h * h)

    want = np.array([[log_dens(x, train[k]) for k in range(3)] for x in test])
    want -= logsumexp(want, axis=1, keepdims=True)
    np.testing.assert_allclose(maze_report.kde_log_posterior(train, test, h), want, atol=1e-10)
    # leave-one-out: each training point is scored without itself
    flat = train.reshape(-1, 2)
    want_loo = np.array([[log_dens(x, np.delete(train[k], i % 4, 0) if k == i // 4 else train[k]) for k in range(3)]
                         for i, x in enumerate(flat)])
    # the leave-one-out densities of the point's own skill use m - 1 points, the others m
    for i in range(len(flat)):
        for k in range(3):
            if k != i // 4:
                want_loo[i, k] = log_dens(flat[i], train[k]) + math.log(4) - math.log(3)
    want_loo -= logsumexp(want_loo, axis=1, keepdims=True)
    np.testing.assert_allclose(maze_report.kde_log_posterior(train, flat, h, loo=True), want_loo, atol=1e-10)


def test_information_bound_separated_and_independent():
    sep = clustered()[:, :, -1]
    assert maze_report.mutual_information_bound(sep, seed=0) > math.log(10) - 0.1
    rng = np.random.default_rng(1)
    same = rng.uniform(0, 3, (10, 20, 2))  # every skill ends anywhere: no information
    assert abs(maze_report.mutual_information_bound(same, seed=0)) < 0.25
    with pytest.raises(ValueError, match=">= 4 trajectories"):
        maze_report.mutual_information_bound(sep[:, :3], seed=0)


def test_information_bound_survives_an_outlier():
    """Tight clusters pick the narrowest kernel; one held-out point of skill 0 sitting in skill 1's cluster
    then has log q_kde(0 | x) of about -1e4. The uniform floor caps its cost at log(floor / K)."""
    K, M = 10, 20
    centres = np.stack([np.arange(K) * 1.0, np.zeros(K)], 1)
    x = np.repeat(centres[:, None], M, 1) + np.random.default_rng(0).normal(0, 0.001, (K, M, 2))
    a, b = maze_report.split_masks(K, M, 0)
    j = int(np.flatnonzero(b[0])[0])  # held out in the first fold
    x[0, j] = centres[1]
    got = maze_report.mutual_information_bound(x, seed=0)
    # fold 1: every held-out point scores log(1 - floor + floor / K) except the outlier, log(floor / K).
    # fold 2: the outlier is a training point of skill 0 inside skill 1's cluster, so skill 1's 10 test
    # points get q_kde(1 | x) = 10 / 11 (kernels ~1 at these distances); the rest score the best.
    best, worst, shared = math.log(0.99 + 0.001), math.log(0.001), math.log(0.99 * 10 / 11 + 0.001)
    n = K * M // 2
    want = math.log(K) + 0.5 * (((n - 1) * best + worst) / n + ((n - 10) * best + 10 * shared) / n)
    assert got == pytest.approx(want, abs=1e-3)
    assert maze_report.mutual_information_bound(x, seed=0, floor=1e-300) < got - 2  # the outlier dominates
    with pytest.raises(ValueError, match="floor"):
        maze_report.mutual_information_bound(x, seed=0, floor=0)


def test_independence_test_rejects_only_dependence():
    dep = maze_report.independence_test(clustered()[:, :, -1], "square_a", seed=0)
    assert dep["mmd_reject"] and dep["mmd_statistic"] > 0.05
    walks = maze_env.random_walk("square_a", 200, 50, seed=3).reshape(10, 20, 51, 2)[:, :, -1]
    ind = maze_report.independence_test(walks, "square_a", seed=0)
    assert not ind["mmd_reject"] and abs(ind["mmd_statistic"]) < dep["mmd_statistic"] / 5


def chain_components(points, link):
    """Brute force: connected components of the graph joining points at most `link` apart."""
    n, comp = len(points), [-1] * len(points)
    for i in range(n):
        if comp[i] >= 0:
            continue
        comp[i], stack = i, [i]
        while stack:
            a = stack.pop()
            for b in range(n):
                if comp[b] < 0 and math.dist(points[a], points[b]) <= link:
                    comp[b] = i
                    stack.append(b)
    return comp


def test_final_state_modes_match_brute_force_chains():
    rng = np.random.default_rng(0)
    centres = rng.uniform(-2, 2, (6, 2))
    which = rng.integers(0, 6, (5, 8))  # K=5 skills, M=8 rollouts: 5 at the skill's own centre, 3 anywhere
    which[:, :5] = rng.integers(0, 6, (5, 1))  # (so that no skill has a tie for its most common place)
    final = centres[which] + rng.normal(0, 0.1, (5, 8, 2))
    got = maze_report.final_state_modes(final, link=0.3)
    comp = np.array(chain_components(final.reshape(-1, 2).tolist(), 0.3)).reshape(5, 8)
    modes = []
    for row in comp:  # the most common component of each skill
        values, counts = np.unique(row, return_counts=True)
        modes.append(values[counts.argmax()])
    assert got["final_modes"] == len(set(modes))
    assert got["mode_purity"] == pytest.approx(np.mean(comp == np.array(modes)[:, None]))
    # 10 skills, all of whose rollouts end in one of two exact places, skill 9 once elsewhere: 2 modes
    tight = np.zeros((10, 20, 2))
    tight[5:] = [3.0, 0.0]
    tight[9, 0] = [0.0, 3.0]
    got = maze_report.final_state_modes(tight)
    assert (got["final_modes"], got["mode_purity"]) == (2.0, 199 / 200)
    # skill 9's centroid is (2.85, 0.15): 19 rollouts 0.15 sqrt(2) from it, one 2.85 sqrt(2); the rest 0
    assert got["final_spread"] == pytest.approx(math.sqrt(2) * (19 * 0.15 + 2.85) / 20 / 10)
    spread = clustered(spread=0.0)[:, :, -1]  # one distinct spot per skill
    assert maze_report.final_state_modes(spread)["final_modes"] >= 9


def test_trajectory_metrics_final_coverage_definition():
    tr = clustered(spread=0.0)
    m = maze_report.trajectory_metrics(tr, "square_a", seed=0)
    assert m["coverage_final_0.5"] == maze_env.coverage(tr[:, :, -1], "square_a", 0.5)
    assert m["coverage_all_0.1"] == maze_env.coverage(tr, "square_a", 0.1)
    assert m["final_state_accuracy"] == 1.0


HEAD = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parents[1], capture_output=True,
                      text=True).stdout.strip()  # a commit after the core fix


def write_run(root: Path, maze: str, method: str, seed: int, positions: np.ndarray, frames=125_000, commit=HEAD,
              batch=None):
    d = root / maze / method / f"seed{seed}"
    maze_env.save_trajectories(d / "trajectories.npz", positions, np.eye(positions.shape[0]), layout=maze,
                               frames=frames)
    if commit is not None:
        (d / "config.json").write_text(json.dumps({"git_commit": commit, "batch_size": batch}))


def places_mmd_exact(G, K=10, sep=3.0, bandwidths=(0.1, 0.325, 0.55, 0.775, 1.0)):
    """Population MMD^2 between p(s, z) and p(s) p(z) by enumeration: skill z sits at spot z mod G (a point)."""
    radius = sep / (2 * math.sin(math.pi / G)) if G > 1 else 0.0
    spot = np.array([[radius * math.cos(2 * math.pi * (z % G) / G), radius * math.sin(2 * math.pi * (z % G) / G)]
                     for z in range(K)])
    ds2 = ((spot[:, None] - spot[None]) ** 2).sum(-1)  # (K, K) squared state distances
    dz2 = 2.0 * (1 - np.eye(K))  # one-hot skills
    total = 0.0
    for b in bandwidths:
        ks, kz = np.exp(-ds2 / (2 * b * b)), np.exp(-dz2 / (2 * b * b))
        joint = (ks * kz).mean()  # (s_z, z) against (s_z', z')
        product = ks.mean() * kz.mean()  # state and skill drawn independently on both sides
        cross = np.einsum("ac,ab->", ks, kz) / K**3  # (s_a, a) against (s_c, b)
        total += joint + product - 2 * cross
    return total / len(bandwidths)


def test_corner_share_definition():
    lay = maze_env.get_layout("square_a")
    vert = [w for w in lay.walls if w[0, 0] == w[1, 0]]
    hori = [w for w in lay.walls if w[0, 1] == w[1, 1]]
    ends_h = {tuple(e) for w in hori for e in w}
    corner = next(tuple(e) for w in vert for e in w if tuple(e) in ends_h)  # where the two kinds meet
    mid = vert[0].mean(0)  # half a cell from every horizontal wall
    pts = np.array([corner, np.add(corner, [0.01, -0.01]), mid, lay.start, np.add(corner, [0.1, 0.1])])
    got = [maze_report.corner_share(p[None], "square_a") for p in pts]
    assert got == [1.0, 1.0, 0.0, 0.0, 0.0]
    assert maze_report.corner_share(pts, "square_a") == pytest.approx(2 / 5)


def test_mmd_of_places_matches_enumeration_and_prefers_tight_spots():
    for G in (1, 2, 5, 10):
        assert maze_report.mmd_of_places(G, 0.0) == pytest.approx(places_mmd_exact(G), abs=2e-3)  # MC sd ~3e-4
    tight = [maze_report.mmd_of_places(G, 0.03) for G in (1, 2, 4, 10)]
    spread = [maze_report.mmd_of_places(G, 0.27) for G in (1, 2, 4, 10)]
    assert tight == sorted(tight) and spread == sorted(spread)  # more spots: more MMD
    assert all(t > s for t, s in zip(tight[1:], spread[1:], strict=True))  # tighter spots: more MMD


def mock_median(summary, method):
    cov = {s: per["coverage_all_0.5"] for s, per in summary["per_seed"][f"square_a/{method}"].items()}
    return min(cov, key=lambda s: (cov[s], s))  # two seeds: the lower one


def test_median_seed_is_the_middle_coverage():
    def m(*covs, seeds=None):
        return {s: {"coverage_all_0.5": c} for s, c in zip(seeds or range(len(covs)), covs, strict=True)}

    assert maze_report.median_seed(m(0.5, 0.9, 0.7)) == 2
    assert maze_report.median_seed(m(0.1, 0.4, 0.3, 0.2)) == 3  # even count: the lower middle one (0.2)
    assert maze_report.median_seed(m(0.4, 0.4, seeds=[7, 3])) == 3  # a tie goes to the lower seed
    assert maze_report.median_seed(m(0.8, seeds=[5])) == 5


@pytest.mark.slow
def test_report_end_to_end(tmp_path):
    src, out = tmp_path / "src", tmp_path / "out"
    for s in (0, 1):
        write_run(src, "square_a", "husd", s, clustered(seed=s))
        write_run(src, "square_a", "cic", s, maze_env.random_walk("square_a", 200, 50, seed=s).reshape(10, 20, 51, 2))
        write_run(src, "square_a", "husd_lambda100", s, clustered(seed=s + 5))
    other = maze_report.OTHER_BATCH
    write_run(src, "square_a", f"cic_batch{other}", 0, clustered(seed=9))
    write_run(src, "square_tree", "husd_30skills", 0, clustered(K=30, layout="square_tree"), frames=2000)
    summary = maze_report.report(src, out)
    assert summary["stale_runs"] == [] and "Stale" not in (out / "tables.md").read_text()
    agg = summary["aggregate"]
    assert agg["square_a/husd"]["n"] == 2 and agg["square_a/husd"]["final_state_accuracy"][0] == 1.0
    assert agg["square_a/cic"]["final_state_accuracy"][0] < 0.4  # random walks: no skills
    assert "square_a/random" in agg and "square_tree/random_30skills" in agg
    assert agg["square_tree/husd_30skills"]["reduced_budget"]
    text = (out / "tables.md").read_text()
    assert "### square_a, 10 skills" in text and "lambda = 15 (husd)" in text and "lambda = 100 " in text
    assert "Reduced budget" in text and "square_tree/husd_30skills" in text
    assert "| 0.27 | " in text.split("### What the MMD term alone prefers")[1]  # the computed table, row by spread
    head = text.split(f"### Headline: 10 skills, both mazes, batch {maze_report.STUDY_BATCH}")[1].split("###")[0]
    husd = agg["square_a/husd"]
    assert (f"| HUSD | 2, - | {husd['coverage_all_0.5'][0]:.2f} ± {husd['coverage_all_0.5'][1]:.2f} | 1.00 ± 0.00 |"
            in head) and "| MOSS | -, - | - |" in head  # seeds per maze; a method without runs shows dashes
    batch = text.split("### Batch size on square_a")[1]
    study = maze_report.STUDY_BATCH
    assert f"| cic, batch {study} | 2 |" in batch and f"| cic, batch {other} | 1 |" in batch
    assert f"| husd, batch {study} | 2 |" in batch and f"husd, batch {other}" not in batch
    for f in ("figure_methods.png", "figure_30skills.png", "figure_lambda.png", "figure_methods_seeds.png",
              "figure_lambda_seeds.png", "summary.json"):
        assert (out / f).stat().st_size > 0
    # each panel shows the median seed of its group by coverage (the lower of two), and says so in the caption
    shown = summary["figures"]["methods"]["shown"]
    cov = {s: per["coverage_all_0.5"] for s, per in summary["per_seed"]["square_a/cic"].items()}
    assert shown["square_a/cic"] == min(cov, key=lambda s: (cov[s], s))
    assert summary["figures"]["lambda"]["shown"] == {"square_a/husd": shown["square_a/husd"],
                                                      "square_a/husd_lambda100": mock_median(summary, "husd_lambda100")}
    assert "median seed" in text and "`figure_30skills.png`: 30 skills on square_tree" in text
    assert (out / "square_a" / "husd" / "seed1" / "trajectories.npz").exists()  # copied beside the tables
    assert not [p for p in out.rglob("*") if ".tmp" in p.name]  # every temporary file was renamed into place
    # the standard error is that of the two seeds
    per = summary["per_seed"]["square_a/cic"]
    v = [per[0]["coverage_all_0.5"], per[1]["coverage_all_0.5"]]
    assert agg["square_a/cic"]["coverage_all_0.5"][1] == pytest.approx(np.std(v, ddof=1) / math.sqrt(2))


@pytest.mark.slow
def test_runs_from_before_the_core_fix_are_refused_or_marked(tmp_path):
    src = tmp_path / "src"
    before = subprocess.run(["git", "rev-parse", maze_report.CORE_FIX + "~1"], cwd=maze_report.ROOT,
                            capture_output=True, text=True).stdout.strip()
    write_run(src, "square_a", "husd", 0, clustered(seed=0))
    write_run(src, "square_a", "husd", 1, clustered(seed=1), commit=before)
    write_run(src, "square_a", "cic", 0, clustered(seed=2), commit=None)  # no config.json: cannot be shown current
    with pytest.raises(ValueError, match=r"2 run\(s\) .* before the straight-through action clamp"):
        maze_report.report(src, tmp_path / "out")
    assert not (tmp_path / "out").exists()  # nothing written
    summary = maze_report.report(src, tmp_path / "out", allow_stale=True)
    assert summary["stale_runs"] == ["square_a/cic/seed0", "square_a/husd/seed1"]
    assert "**Stale: 2 of 3 runs" in (tmp_path / "out" / "tables.md").read_text()
    assert not maze_report.trained_before_core_fix(maze_report.CORE_FIX) and maze_report.trained_before_core_fix(before)


def test_runs_at_another_batch_than_their_place_in_the_grid_are_refused(tmp_path):
    study, other = maze_report.STUDY_BATCH, maze_report.OTHER_BATCH
    assert maze_report.expected_batch("cic") == study and maze_report.expected_batch(f"cic_batch{other}") == other
    assert maze_report.expected_batch("husd_lambda100") == study and maze_report.expected_batch("dads") is None
    src = tmp_path / "src"
    write_run(src, "square_a", "cic", 0, clustered(seed=0), batch=study)
    write_run(src, "square_a", f"cic_batch{other}", 0, clustered(seed=1), batch=other)
    write_run(src, "square_tree", "moss", 1, clustered(seed=2, layout="square_tree"), batch=other)  # misfiled
    with pytest.raises(ValueError, match=rf"1 run\(s\) .* another batch .* square_tree/moss/seed1 \(batch {other}"):
        maze_report.report(src, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_replace_atomically_keeps_the_old_file_when_a_write_fails(tmp_path):
    path = tmp_path / "tables.md"
    path.write_text("old, whole")

    def half_write(tmp):
        tmp.write_text("new, half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        maze_report.replace_atomically(path, half_write)
    assert path.read_text() == "old, whole" and sorted(tmp_path.iterdir()) == [path]
    maze_report.replace_atomically(path, lambda tmp: tmp.write_text("new, whole"))
    assert path.read_text() == "new, whole" and sorted(tmp_path.iterdir()) == [path]


def test_report_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="no finished runs"):
        maze_report.report(tmp_path, tmp_path / "out")
    with pytest.raises(SystemExit, match="no finished runs"):  # the command line says it without a traceback
        maze_report.main(["--runs-from", str(tmp_path), "--out", str(tmp_path / "out")])
    with pytest.raises(SystemExit):
        maze_report.main(["--workers", "0"])
    write_run(tmp_path / "a", "nowhere", "husd", 0, clustered())
    with pytest.raises(ValueError, match="not a maze layout"):
        maze_report.report(tmp_path / "a", tmp_path / "out")
    bad = tmp_path / "b" / "square_a" / "husd" / "seedX" / "trajectories.npz"
    bad.parent.mkdir(parents=True)
    bad.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="seed<k>"):
        maze_report.report(tmp_path / "b", tmp_path / "out")


def test_study_grid():
    runs = maze_report.study_runs([0, 1, 2])
    # 5 methods x 2 mazes, 6 lambdas (the default, 15, is the husd run), 3 with 30 skills, 5 at the other batch
    assert len(runs) == 3 * (10 + 6 + 3 + 5)
    assert next(r for r in runs if r.method == "moss_30skills").flags == ("--skill-dim", "60")
    names = {(r.maze, r.method) for r in runs}
    assert ("square_a", "husd_lambda100000") in names and ("square_a", "husd_lambda10") in names
    assert ("square_tree", "cic_30skills") in names
    assert [r.seed for r in runs[:24]] == [0] * 24  # seed 0 of every panel first
    assert ("square_tree", "moss") in names and next(r for r in runs if r.method == "moss").script == "moss_ddpg.py"
    study, other = maze_report.STUDY_BATCH, maze_report.OTHER_BATCH
    assert {study, other} == {128, 256}
    assert maze_report.SCRIPT_BATCH == husd_ddpg.resolve(husd_ddpg.Args())[0].batch_size  # the maze default
    assert ("square_a", f"cic_batch{other}") in names
    flags = {b: () if b == maze_report.SCRIPT_BATCH else ("--batch-size", str(b)) for b in (study, other)}
    assert next(r for r in runs if r.method == f"cic_batch{other}").flags == flags[other]
    assert next(r for r in runs if r.method == "cic").flags == flags[study]  # every study run at one batch
    assert next(r for r in runs if r.method == "husd_lambda100").flags == ("--mmd-lambda", "100", *flags[study])
    assert {r.script for r in runs} == set(maze_report.SCRIPTS.values())
    # the large-lambda investigation is launched only when named; its reward scale is 15 / lambda
    assert not any("rescaled" in r.method for r in runs)
    extra = maze_report.study_runs([0], ("large_lambda",))
    assert [(r.method, r.flags) for r in extra] == [
        ("husd_lambda10000_rescaled", ("--mmd-lambda", "10000", "--intrinsic-reward-scale", "0.0015")),
        ("husd_lambda100000_rescaled", ("--mmd-lambda", "100000", "--intrinsic-reward-scale", "0.00015")),
        ("husd_lambda10000_rescaled_rawspace",
         ("--mmd-lambda", "10000", "--intrinsic-reward-scale", "0.0015", "--mmd-space", "raw")),
        ("husd_lambda10000_rescaled_batch256",
         ("--mmd-lambda", "10000", "--intrinsic-reward-scale", "0.0015", "--batch-size", "256")),
        ("husd_lambda10000_rescaled_noise005",
         ("--mmd-lambda", "10000", "--intrinsic-reward-scale", "0.0015", "--stddev", "0.05"))]
    cfg = maze_report.resolved_config(extra[2])
    assert (cfg["intrinsic_reward_scale"], cfg["mmd_lambda"], cfg["mmd_space"]) == (0.0015, 10000, "raw")
    assert maze_report.resolved_config(extra[4])["stddev"] == 0.05


def test_training_scalars_keep_the_last_value_of_a_step_logged_twice(tmp_path):
    from torch.utils.tensorboard import SummaryWriter

    for values in ({1000: 0.5, 2000: 0.7}, {2000: 0.8, 3000: 0.9}):  # a run, then its resume from step 1000
        w = SummaryWriter(str(tmp_path))
        for step, v in values.items():
            w.add_scalar("charts/r_mmd", v, step)
            w.add_scalar("charts/not_kept", v, step)
        w.close()
    rows = maze_report.training_scalars(tmp_path).splitlines()
    assert rows[0] == "tag,step,value"
    assert rows[1:] == ["charts/r_mmd,1000,0.5", "charts/r_mmd,2000,0.8", "charts/r_mmd,3000,0.9"]


@pytest.mark.slow
def test_launch_skips_done_runs_and_records_failure(tmp_path):
    runs_dir, out = tmp_path / "runs", tmp_path / "out"
    tiny = ("--num-train-frames", "300", "--num-seed-frames", "100", "--batch-size", "32", "--hidden-dim", "16",
            "--num-eval-trajectories", "4")
    run = maze_report.Run("square_a", "cic", 0)
    assert maze_report.launch(run, runs_dir, out, False, tiny) == "done"
    assert (out / "square_a" / "cic" / "seed0" / "trajectories.npz").exists()
    assert maze_report.launch(run, runs_dir, out, False, tiny) == "skipped"
    broken = maze_report.Run("square_a", "husd", 0, ("--mmd-lambda", "-1"))
    assert maze_report.launch(broken, runs_dir, out, False, tiny) == "failed"
    info = json.loads((runs_dir / "square_a" / "husd" / "seed0" / "failed.json").read_text())
    assert info["returncode"] != 0 and any("mmd-lambda" in line for line in info["log_tail"])
    assert maze_report.launch(broken, runs_dir, out, False, tiny) == "failed"  # not retried by default
    fixed = maze_report.Run("square_a", "husd", 0)
    assert maze_report.launch(fixed, runs_dir, out, True, tiny) == "done"
    assert not (runs_dir / "square_a" / "husd" / "seed0" / "failed.json").exists()


@pytest.mark.slow
def test_adopt_checks_the_settings_before_copying(tmp_path):
    made, runs_dir, out = tmp_path / "made", tmp_path / "runs", tmp_path / "out"
    tiny = ("--num-train-frames", "300", "--num-seed-frames", "100", "--batch-size", "32", "--hidden-dim", "16",
            "--num-eval-trajectories", "4")
    assert maze_report.launch(maze_report.Run("square_a", "husd", 1, ("--mmd-lambda", "100")), made, out, False,
                              tiny) == "done"
    src = made / "square_a" / "husd" / "seed1"
    with pytest.raises(ValueError, match="num_train_frames = 300 there, 125000 here"):
        maze_report.adopt(src, "square_a/husd_lambda100/seed1", runs_dir, out)  # not the study's budget
    with pytest.raises(ValueError, match="mmd_lambda = 100.0 there, 15.0 here"):
        maze_report.adopt(src, "square_a/husd/seed1", runs_dir, out, tiny)
    with pytest.raises(ValueError, match="not a run of the study"):
        maze_report.adopt(src, "square_a/husd_lambda7/seed1", runs_dir, out, tiny)
    assert not runs_dir.exists()  # nothing copied on a mismatch
    cfg = json.loads((src / "config.json").read_text())
    del cfg["intrinsic_reward_scale"]  # as a run made before the flag existed: it reads as the default
    (src / "config.json").write_text(json.dumps(cfg))
    run = maze_report.adopt(src, "square_a/husd_lambda100/seed1", runs_dir, out, tiny)
    dest = runs_dir / run.rel
    assert (dest / "done.json").read_text() == (src / "done.json").read_text()
    assert json.loads((dest / "adopted_from.json").read_text())["source"] == str(src.resolve())
    assert (out / run.rel / "trajectories.npz").exists()
    assert maze_report.launch(run, runs_dir, out, False, tiny) == "skipped"  # the launcher takes it as done
    with pytest.raises(FileExistsError):
        maze_report.adopt(src, "square_a/husd_lambda100/seed1", runs_dir, out, tiny)
    (src / "done.json").unlink()
    with pytest.raises(FileNotFoundError, match="only a finished run"):
        maze_report.adopt(src, "square_a/husd_lambda100/seed2", runs_dir, out, tiny)


def test_launch_lock_keeps_two_launchers_apart(tmp_path):
    import os
    import subprocess
    import sys
    run = maze_report.Run("square_a", "cic", 0)
    run_dir = tmp_path / "runs" / run.rel
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        run_dir.mkdir(parents=True)
        (run_dir / "launch.lock").write_text(f"{holder.pid}\n")  # a live launcher holds the run
        assert maze_report.launch(run, tmp_path / "runs", tmp_path / "out", False, ("--bad-flag",)) == "busy"
        assert not (run_dir / "failed.json").exists() and (run_dir / "launch.lock").exists()
        assert maze_report.run_state(run, tmp_path / "runs") == "training"
    finally:
        holder.kill()
        holder.wait()
    assert maze_report.take_lock(run_dir)  # its launcher died: the stale lock is taken over
    assert (run_dir / "launch.lock").read_text().strip() == str(os.getpid())
    assert not maze_report.take_lock(run_dir)  # now held by this live process
    (run_dir / "launch.lock").unlink()
    (run_dir / "checkpoint.pt").write_bytes(b"not a checkpoint")
    assert maze_report.run_state(run, tmp_path / "runs").startswith("interrupted, unreadable checkpoint")
    assert maze_report.run_state(maze_report.Run("square_a", "cic", 1), tmp_path / "runs") == "not started"
    (run_dir / "done.json").write_text("{}")
    assert maze_report.run_state(run, tmp_path / "runs") == "done"


def test_launch_methods_filter_rejects_unknown(tmp_path, capsys):
    with pytest.raises(SystemExit):
        maze_report.main(["--launch", "--methods", "dads", "--runs-dir", str(tmp_path), "--out", str(tmp_path)])
    assert "unknown --methods ['dads']" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        maze_report.main(["--launch", "--methods", "cic_30skills", "--part", "lambda", "--runs-dir", str(tmp_path),
                          "--out", str(tmp_path)])
    assert "no run of the study has --methods ['cic_30skills'], --part ['lambda']" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # the 30-skill runs are all on square_tree
        maze_report.main(["--launch", "--part", "tree30", "--mazes", "square_a", "--runs-dir", str(tmp_path),
                          "--out", str(tmp_path)])
    assert "--mazes ['square_a']" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------
# urlb_report.py
# ---------------------------------------------------------------------------------------------
def finetune_run(root: Path, method: str, task: str, seed: int, ret: float, frames=1000, last=None, header=None):
    d = root / task / method / f"seed{seed}"
    d.mkdir(parents=True)
    (d / "config.json").write_text(json.dumps({"exp_name": method, "env_id": task, "seed": seed, "mode": "finetune",
                                               "num_train_frames": frames}))
    header = header or "frame,episode_reward,normalized_score"
    (d / "eval.csv").write_text(f"{header}\n{frames // 2},1.0,0.0\n{last or frames},{ret},0.0\n")
    return d


def grid(root: Path, methods=("husd_ddpg", "cic_ddpg"), tasks=("walker_run", "walker_stand"), seeds=(0, 1, 2)):
    rng = np.random.default_rng(0)
    scores = {}
    for m in methods:
        for t in tasks:
            for s in seeds:
                ret = rng.uniform(0.2, 1.0) * urlb_env.expert_score(t, "husd")
                scores[(m, t, s)] = ret / urlb_env.expert_score(t, "husd")
                finetune_run(root, m, t, s, ret)
    return scores


def test_urlb_aggregates_match_direct_formulas(tmp_path):
    scores = grid(tmp_path / "runs")
    aggs = urlb_report.main(urlb_report.Args(runs=str(tmp_path / "runs"), out=str(tmp_path / "out"), reps=500))
    for m in ("husd_ddpg", "cic_ddpg"):
        x = np.array([[scores[(m, t, s)] for t in ("walker_stand", "walker_run")] for s in range(3)])
        assert aggs[m]["IQM"][0] == pytest.approx(trim_mean(x.ravel(), 0.25))
        assert aggs[m]["Mean"][0] == pytest.approx(x.mean())
        assert aggs[m]["Median"][0] == pytest.approx(np.median(x.mean(0)))  # rliable: median of the task means
        assert aggs[m]["OG"][0] == pytest.approx(np.mean(np.maximum(1 - x, 0)))
        for name in urlb_report.METRICS:
            point, lo, hi = aggs[m][name]
            assert lo <= point <= hi
    saved = json.loads((tmp_path / "out" / "aggregates.json").read_text())
    assert set(saved) == {"husd_ddpg", "cic_ddpg"} and len(saved["husd_ddpg"]["IQM"]) == 3
    report = (tmp_path / "out" / "report.md").read_text()
    assert "0.7962" in report and "964 ± 4" in report  # the paper's numbers beside ours
    assert (tmp_path / "out" / "aggregates.png").stat().st_size > 0
    again = urlb_report.main(urlb_report.Args(runs=str(tmp_path / "runs"), out=str(tmp_path / "out2"), reps=500))
    assert again == aggs  # seeded bootstrap
    husd_alone = urlb_report.aggregates({"husd_ddpg": urlb_report.build_matrices(
        urlb_report.collect(tmp_path / "runs")[0], "husd", False)[0]["husd_ddpg"]}, reps=500, seed=0)
    assert husd_alone["husd_ddpg"] == aggs["husd_ddpg"]  # a method's intervals do not depend on the others


def test_urlb_learning_curves_labels_and_task_filter(tmp_path):
    """Curves: mean and standard error over seeds of return / expert at each frame; --labels keeps two
    versions of one method apart; --tasks restricts the report."""
    rng = np.random.default_rng(1)
    rets = {}
    for version in ("new", "old"):
        for task in ("walker_stand", "walker_run"):
            for s in range(3):
                d = tmp_path / version / task / "ddpg" / f"seed{s}"
                d.mkdir(parents=True)
                (d / "config.json").write_text(json.dumps({"exp_name": "ddpg", "env_id": task, "seed": s,
                                                           "mode": "finetune", "num_train_frames": 20}))
                r = rng.uniform(0, 900, 2)
                rets[(version, task, s)] = r
                (d / "eval.csv").write_text(f"frame,episode_reward,normalized_score\n10,{r[0]},0\n20,{r[1]},0\n")
    with pytest.raises(ValueError, match="one label per --runs folder"):
        urlb_report.main(urlb_report.Args(runs=(str(tmp_path / "new"),), labels=("a", "b"), out=str(tmp_path / "o")))
    with pytest.raises(ValueError, match="unknown task"):
        urlb_report.main(urlb_report.Args(runs=(str(tmp_path / "new"),), tasks=("walker_jog",), out=str(tmp_path)))
    aggs = urlb_report.main(urlb_report.Args(runs=(str(tmp_path / "new"), str(tmp_path / "old")), labels=("a", "b c"),
                                             tasks=("walker_stand",), out=str(tmp_path / "o"), reps=50))
    assert set(aggs) == {"ddpg (a)", "ddpg (b c)"}
    results, _ = urlb_report.collect(tmp_path / "old", "b c")
    curves = urlb_report.learning_curves(results, {"ddpg (b c)": [0, 1, 2]}, ["walker_stand"], "husd")
    frames, mean, se, n = curves[("ddpg (b c)", "walker_stand")]
    x = np.array([rets[("old", "walker_stand", s)] for s in range(3)]) / 984
    assert list(frames) == [10, 20] and n == 3
    np.testing.assert_allclose(mean, x.mean(0))
    np.testing.assert_allclose(se, x.std(0, ddof=1) / np.sqrt(3))
    table = (tmp_path / "o" / "curves.md").read_text()
    row = next(line for line in table.splitlines() if line.startswith("| 20 | "))
    assert row.endswith(f" | {x.mean(0)[1]:.3f} ± {se[1]:.3f} |")  # the columns: ddpg (a), then ddpg (b c)
    assert "walker_run" not in table and '--labels a "b c" --tasks walker_stand' in table
    assert (tmp_path / "o" / "curves.png").stat().st_size > 10_000
    assert (tmp_path / "o" / "per_task.png").stat().st_size > 10_000


def test_urlb_missing_runs_are_named_or_dropped(tmp_path):
    grid(tmp_path / "runs")
    missing = tmp_path / "runs" / "walker_run" / "cic_ddpg" / "seed2"
    for f in missing.iterdir():
        f.unlink()
    missing.rmdir()
    with pytest.raises(ValueError, match="cic_ddpg walker_run seed 2"):
        urlb_report.main(urlb_report.Args(runs=str(tmp_path / "runs"), out=str(tmp_path / "out"), reps=100))
    aggs = urlb_report.main(urlb_report.Args(runs=str(tmp_path / "runs"), out=str(tmp_path / "out"), reps=100,
                                             allow_missing=True))
    assert "cic_ddpg" in aggs
    assert "seeds [2] dropped" in (tmp_path / "out" / "report.md").read_text()
    # a method half-way through its first seed: an error naming what it lacks, or left out with a note
    finetune_run(tmp_path / "runs", "moss_ddpg", "walker_stand", 0, 500.0)
    with pytest.raises(ValueError, match=r"moss_ddpg has no finished run on task\(s\) \['walker_run'\]"):
        urlb_report.main(urlb_report.Args(runs=str(tmp_path / "runs"), out=str(tmp_path / "o2"), reps=100))
    with_moss = urlb_report.main(urlb_report.Args(runs=str(tmp_path / "runs"), out=str(tmp_path / "o2"), reps=100,
                                                  allow_missing=True))
    assert with_moss == aggs  # the others' numbers do not move
    report = (tmp_path / "o2" / "report.md").read_text()
    assert "moss_ddpg: left out (has no finished run on task(s) ['walker_run']" in report
    assert "| moss_ddpg |" not in report
    assert f"--out {tmp_path / 'o2'} --reps 100 --allow-missing`" in report  # the command that reproduces it
    alone = tmp_path / "alone"
    finetune_run(alone, "moss_ddpg", "walker_stand", 0, 500.0)
    finetune_run(alone, "moss_ddpg", "walker_run", 1, 500.0)
    with pytest.raises(ValueError, match="no method has a seed with a finished run on every task"):
        urlb_report.main(urlb_report.Args(runs=str(alone), out=str(tmp_path / "o3"), reps=100, allow_missing=True))


def test_urlb_report_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        urlb_report.main(urlb_report.Args(runs=str(tmp_path / "nope"), out=str(tmp_path / "o")))
    with pytest.raises(FileNotFoundError, match="no finished finetuning runs"):
        urlb_report.main(urlb_report.Args(runs=str(tmp_path), out=str(tmp_path / "o")))
    a = tmp_path / "a"
    finetune_run(a, "husd_ddpg", "walker_run", 0, 500.0)
    finetune_run(a, "husd_ddpg", "walker_stand", 0, 500.0, frames=2000)
    with pytest.raises(ValueError, match="different finetuning budgets"):
        urlb_report.main(urlb_report.Args(runs=str(a), out=str(tmp_path / "o")))
    b = tmp_path / "b"
    finetune_run(b, "husd_ddpg", "walker_run", 0, 500.0, header="frame,return")
    with pytest.raises(ValueError, match="lacks the column"):
        urlb_report.main(urlb_report.Args(runs=str(b), out=str(tmp_path / "o")))
    c = tmp_path / "c"
    finetune_run(c, "husd_ddpg", "walker_run", 0, 500.0)
    finetune_run(c, "cic_ddpg", "walker_stand", 0, 500.0)
    with pytest.raises(ValueError, match="no finished run on task"):
        urlb_report.main(urlb_report.Args(runs=str(c), out=str(tmp_path / "o")))
    d = tmp_path / "d"
    finetune_run(d, "husd_ddpg", "walker_run", 0, 500.0)
    finetune_run(d, "husd_ddpg", "walker_run", 1, 500.0, last=600)  # stopped early: listed, not averaged
    finetune_run(d, "husd_ddpg", "walker_run", 2, 400.0)
    urlb_report.main(urlb_report.Args(runs=str(d), out=str(tmp_path / "o"), reps=100))
    assert "frame 600 of 1000 (unfinished)" in (tmp_path / "o" / "report.md").read_text()
    e = tmp_path / "e"
    finetune_run(e, "husd_ddpg", "cartpole_swingup", 0, 500.0)
    with pytest.raises(ValueError, match="not a URLB task"):
        urlb_report.main(urlb_report.Args(runs=str(e), out=str(tmp_path / "o")))


def test_paper_reference_table():
    assert urlb_report.PAPER_TABLE4["husd_ddpg"]["walker_flip"] == (625.0, 25.0)
    assert urlb_report.PAPER_TABLE4["cic_ddpg"]["jaco_reach_top_right"] == (159.0, 8.0)
    assert urlb_report.PAPER_TABLE4["moss_ddpg"]["walker_flip"] == (772.0, 35.0)  # MOSS's row, under its exp_name
    assert set(urlb_report.PAPER_AGGREGATES) == {"husd_ddpg", "cic_ddpg", "apt_ddpg", "becl_ddpg"}


# ---------------------------------------------------------------------------------------------
# sweep.py
# ---------------------------------------------------------------------------------------------
def test_sweep_grid_dependencies_and_skipping(tmp_path):
    a = sweep.Args(runs_dir=str(tmp_path), seeds=(0, 1), domains=("walker", "jaco"), dry_run=True)
    jobs = sweep.build_jobs(a)
    assert len(jobs) == 5 * 2 * (2 + 8) + 2 * 8  # 5 methods pretrain and finetune; the control finetunes only
    by_name = {j.name: j for j in jobs}
    control = by_name["finetune/walker_flip/ddpg/seed1"]
    assert control.depends_on is None and control.snapshot is None and "--from-scratch" in control.command
    assert "--snapshot-path" not in control.command and control.run_dir == tmp_path / "finetune/walker_flip/ddpg/seed1"
    assert not any(j.name.startswith("pretrain/") and "/ddpg/" in j.name for j in jobs)
    ft = by_name["finetune/jaco_reach_top_left/becl_ddpg/seed1"]
    assert ft.depends_on == "pretrain/jaco/becl_ddpg/seed1"
    snap = ft.command[ft.command.index("--snapshot-path") + 1]
    assert snap == str(sweep.pretrain_dir(a, "becl_ddpg.py", "jaco", 1) / "snapshot_2000000.pt")
    assert "--resume" in ft.command and ft.command[ft.command.index("--num-train-frames") + 1] == "100000"
    pre = by_name["pretrain/walker/husd_ddpg/seed0"]
    i = pre.command.index("--snapshot-frames")
    assert pre.command[i + 1:i + 5] == ["100000", "500000", "1000000", "2000000"]
    # a complete pretraining run (done.json and its final snapshot) is skipped; done.json alone is not enough
    pre.run_dir.mkdir(parents=True)
    (pre.run_dir / "done.json").write_text("{}")
    assert not {j.name: j for j in sweep.build_jobs(a)}[pre.name].complete
    (pre.run_dir / "snapshot_2000000.pt").write_bytes(b"")
    assert {j.name: j for j in sweep.build_jobs(a)}[pre.name].complete
    status = sweep.main(a)
    assert status[pre.name] == "complete" and status[ft.name] == "dry-run"


@pytest.mark.parametrize("bad, match", [
    ({"scripts": ("dqn.py",)}, "unknown script"), ({"domains": ("cheetah",)}, "unknown domain"),
    ({"tasks": ("walker_jump",)}, "unknown task"), ({"tasks": ("jaco_reach_top_left",), "domains": ("walker",)},
                                                    "belong to no domain"),
    ({"seeds": (0, 0)}, "distinct"), ({"pretrain_frames": 0}, "pretrain-frames"),
    ({"snapshot_frame": 3_000_000}, "snapshot-frame"), ({"script_args": "--a 'b"}, "shell words"),
    ({"script_args": "--hidden-dim 64 --seed=3"}, "must not set")])
def test_sweep_rejects_bad_flags(tmp_path, bad, match):
    with pytest.raises(ValueError, match=match):
        sweep.build_jobs(sweep.Args(runs_dir=str(tmp_path), **bad))


def test_sweep_finetune_stage_needs_snapshots(tmp_path):
    with pytest.raises(FileNotFoundError, match="snapshot"):
        sweep.build_jobs(sweep.Args(runs_dir=str(tmp_path), stage="finetune", domains=("walker",), seeds=(0,)))


@pytest.mark.slow
def test_tiny_sweep_through_submitit_then_report(tmp_path):
    """The study's whole path on a tiny budget: pretraining then finetuning of one script and the from-scratch
    control on walker, 2 seeds, through submitit's debug executor; a second submission skips everything;
    urlb_report aggregates and draws the curves, per-task and aggregate figures; urlb_skills pictures a snapshot
    (where OpenGL works)."""
    import urlb_env
    import urlb_skills

    tiny = ("--hidden-dim 16 --batch-size 32 --num-seed-frames 100 --eval-every-frames 150 "
            "--num-eval-episodes 1 --buffer-size 2000 --num-sweep-skills 2 --sweep-steps-per-skill 50")
    a = sweep.Args(scripts=("cic_ddpg.py", "ddpg"), domains=("walker",), tasks=("walker_run",), seeds=(0, 1),
                   pretrain_frames=300, finetune_frames=300, script_args=tiny, runs_dir=str(tmp_path / "runs"),
                   launcher="debug", threads=1, checkpoint_every=0)
    status = sweep.main(a)
    assert set(status.values()) == {"done"} and len(status) == 6
    snapshot = tmp_path / "runs" / "pretrain" / "walker" / "cic_ddpg" / "seed1" / "snapshot_300.pt"
    assert snapshot.exists()
    assert set(sweep.main(a).values()) == {"complete"}
    aggs = urlb_report.main(urlb_report.Args(runs=str(tmp_path / "runs"), out=str(tmp_path / "out"), reps=100))
    assert list(aggs) == ["cic_ddpg", "ddpg"]
    curves = (tmp_path / "out" / "curves.md").read_text()
    assert "| 150 | " in curves and "| 300 | " in curves
    for figure in ("curves.png", "per_task.png", "aggregates.png"):
        assert (tmp_path / "out" / figure).stat().st_size > 10_000, figure
    try:
        res = urlb_skills.main(urlb_skills.Args(snapshot=str(snapshot), out=str(tmp_path / "out"), num_skills=2,
                                                steps=10, columns=2, size=32))
    except urlb_env.RenderingUnavailable:
        return
    assert Path(res["png"]).name == "skills_cic_ddpg.png"


@pytest.mark.slow
def test_local_launcher_runs_the_control_and_reports_a_failed_run(tmp_path):
    """Two control runs through submitit's local executor, one of them with an unreadable checkpoint: the good
    one finishes, the bad one is reported failed with its reason in its log, and the report aggregates ddpg."""
    tiny = ("--hidden-dim 16 --batch-size 32 --num-seed-frames 100 --eval-every-frames 100000 "
            "--num-eval-episodes 1 --buffer-size 2000")
    a = sweep.Args(scripts=("ddpg",), domains=("walker",), tasks=("walker_stand", "walker_run"), seeds=(0,),
                   finetune_frames=300, script_args=tiny, runs_dir=str(tmp_path / "runs"), launcher="local",
                   workers=2, threads=1, checkpoint_every=0)
    bad = sweep.finetune_dir(a, "ddpg", "walker_run", 0)
    bad.mkdir(parents=True)
    (bad / "checkpoint.pt").write_bytes(b"not a checkpoint")
    status = sweep.main(a)
    assert status == {"finetune/walker_stand/ddpg/seed0": "done", "finetune/walker_run/ddpg/seed0": "failed"}
    assert "unreadable" in bad.with_suffix(".log").read_text()
    assert (bad / "checkpoint.pt").read_bytes() == b"not a checkpoint"  # the user's file is left as it was
    aggs = urlb_report.main(urlb_report.Args(runs=str(tmp_path / "runs"), out=str(tmp_path / "out"), reps=100))
    assert list(aggs) == ["ddpg"]


@pytest.mark.slow
def test_sweep_failed_pretraining_blocks_its_finetuning(tmp_path):
    a = sweep.Args(scripts=("apt_ddpg.py",), domains=("walker",), tasks=("walker_run",), seeds=(0,),
                   pretrain_frames=300, finetune_frames=300, script_args="--batch-size 2",
                   runs_dir=str(tmp_path / "runs"), launcher="debug")
    status = sweep.main(a)
    assert status == {"pretrain/walker/apt_ddpg/seed0": "failed", "finetune/walker_run/apt_ddpg/seed0": "blocked"}
    log = (tmp_path / "runs" / "pretrain" / "walker" / "apt_ddpg" / "seed0.log").read_text()
    assert "batch-size" in log


def test_sweep_leaves_a_run_another_launcher_holds(tmp_path):
    """A pretraining run whose launch.lock names a live process is 'busy' and not started, nor is the finetuning
    that needs it; a job whose lock another process holds declines to run; a lock left by a dead
    process is taken over, and released when the command ends."""
    import sys

    import runlock

    a = sweep.Args(scripts=("apt_ddpg.py",), domains=("walker",), tasks=("walker_run",), seeds=(0,),
                   pretrain_frames=300, finetune_frames=300, runs_dir=str(tmp_path / "runs"), launcher="debug")
    held = sweep.pretrain_dir(a, "apt_ddpg.py", "walker", 0)
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        held.mkdir(parents=True)
        (held / runlock.LOCK).write_text(f"{holder.pid}\n")
        status = sweep.main(a)
        assert status == {"pretrain/walker/apt_ddpg/seed0": "busy", "finetune/walker_run/apt_ddpg/seed0": "busy"}
        assert not held.with_suffix(".log").exists() and (held / runlock.LOCK).read_text().strip() == str(holder.pid)
        job = sweep.RunCommand([sys.executable, "-c", "raise SystemExit(3)"], tmp_path / "x.log", lock_dir=held)
        assert job() == sweep.BUSY and not (tmp_path / "x.log").exists()
    finally:
        holder.kill()
        holder.wait()
    # now the holder is dead: its lock is stale
    out = tmp_path / "pid.txt"
    copy_lock = f"open({str(out)!r}, 'w').write(open({str(held / runlock.LOCK)!r}).read())"
    job = sweep.RunCommand([sys.executable, "-c", copy_lock], tmp_path / "x.log", lock_dir=held)
    assert job() == 0 and out.read_text().strip() == str(os.getpid())  # the lock was this process's while it ran
    assert not (held / runlock.LOCK).exists()


def test_sweep_slurm_submission_chains_dependencies(tmp_path, monkeypatch):
    """Without a cluster: a stand-in executor records what sweep.py asks SLURM for."""
    calls = []

    class FakeExecutor:
        def __init__(self):
            self.params = {}

        def update_parameters(self, **kw):
            self.params.update(kw)

        def submit(self, fn):
            calls.append((dict(self.params), fn))
            return type("Job", (), {"job_id": str(100 + len(calls))})()

    monkeypatch.setattr(sweep, "make_executor", lambda a, folder: FakeExecutor())
    a = sweep.Args(scripts=("husd_ddpg.py",), domains=("walker",), tasks=("walker_run", "walker_flip"), seeds=(0,),
                   runs_dir=str(tmp_path), launcher="slurm", partition="gpu")
    status = sweep.main(a)
    assert set(status.values()) == {"submitted"} and len(calls) == 3
    assert calls[0][0]["slurm_additional_parameters"] == {}
    assert calls[1][0]["slurm_additional_parameters"] == {"dependency": "afterok:101"}
    assert calls[2][0]["slurm_additional_parameters"] == {"dependency": "afterok:101"}
    assert calls[1][1].raise_on_error  # a failed run must fail its SLURM job, so that afterok holds
