"""The maze study's tools (tools/maze_study.py, maze_metrics.py, maze_figures.py, maze_report.py): the metrics
against brute force, the report end to end, skip / resume / failure of the launcher, adoption and locks, and the
command line."""

import functools
import json
import math
import subprocess
import typing
from pathlib import Path

import numpy as np
import pytest
from scipy.special import logsumexp

import husd_ddpg
import maze_env
from tools import maze_figures, maze_metrics, maze_report, maze_study, runlock


@pytest.fixture(autouse=True, scope="module")
def mmd_of_places_once():
    """maze_metrics.mmd_of_places is a seeded Monte Carlo value (batch 32768) that every report recomputes for
    its table: each (places, spread) is computed once in this module, by the real function."""
    cached = functools.cache(maze_metrics.mmd_of_places)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(maze_metrics, "mmd_of_places", cached)
        mp.setattr(maze_report, "mmd_of_places", cached)  # the name the report's table calls
        yield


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
    np.testing.assert_allclose(maze_metrics.kde_log_posterior(train, test, h), want, atol=1e-10)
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
    np.testing.assert_allclose(maze_metrics.kde_log_posterior(train, flat, h, loo=True), want_loo, atol=1e-10)


def test_information_bound_separated_and_independent():
    sep = clustered()[:, :, -1]
    assert maze_metrics.mutual_information_bound(sep, seed=0) > math.log(10) - 0.1
    rng = np.random.default_rng(1)
    same = rng.uniform(0, 3, (10, 20, 2))  # every skill ends anywhere: no information
    assert abs(maze_metrics.mutual_information_bound(same, seed=0)) < 0.25
    with pytest.raises(ValueError, match=">= 4 trajectories"):
        maze_metrics.mutual_information_bound(sep[:, :3], seed=0)


def test_information_bound_survives_an_outlier():
    """Tight clusters pick the narrowest kernel; one held-out point of skill 0 sitting in skill 1's cluster
    then has log q_kde(0 | x) of about -1e4. The uniform floor caps its cost at log(floor / K)."""
    K, M = 10, 20
    centres = np.stack([np.arange(K) * 1.0, np.zeros(K)], 1)
    x = np.repeat(centres[:, None], M, 1) + np.random.default_rng(0).normal(0, 0.001, (K, M, 2))
    a, b = maze_metrics.split_masks(K, M, 0)
    j = int(np.flatnonzero(b[0])[0])  # held out in the first fold
    x[0, j] = centres[1]
    got = maze_metrics.mutual_information_bound(x, seed=0)
    # fold 1: every held-out point scores log(1 - floor + floor / K) except the outlier, log(floor / K).
    # fold 2: the outlier is a training point of skill 0 inside skill 1's cluster, so skill 1's 10 test
    # points get q_kde(1 | x) = 10 / 11 (kernels ~1 at these distances); the rest score the best.
    best, worst, shared = math.log(0.99 + 0.001), math.log(0.001), math.log(0.99 * 10 / 11 + 0.001)
    n = K * M // 2
    want = math.log(K) + 0.5 * (((n - 1) * best + worst) / n + ((n - 10) * best + 10 * shared) / n)
    assert got == pytest.approx(want, abs=1e-3)
    assert maze_metrics.mutual_information_bound(x, seed=0, floor=1e-300) < got - 2  # the outlier dominates
    with pytest.raises(ValueError, match="floor"):
        maze_metrics.mutual_information_bound(x, seed=0, floor=0)


def test_independence_test_rejects_only_dependence():
    dep = maze_metrics.independence_test(clustered()[:, :, -1], "square_a", seed=0)
    assert dep["mmd_reject"] and dep["mmd_statistic"] > 0.05
    walks = maze_env.random_walk("square_a", 200, 50, seed=3).reshape(10, 20, 51, 2)[:, :, -1]
    ind = maze_metrics.independence_test(walks, "square_a", seed=0)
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
    got = maze_metrics.final_state_modes(final, link=0.3)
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
    got = maze_metrics.final_state_modes(tight)
    assert (got["final_modes"], got["mode_purity"]) == (2.0, 199 / 200)
    # skill 9's centroid is (2.85, 0.15): 19 rollouts 0.15 sqrt(2) from it, one 2.85 sqrt(2); the rest 0
    assert got["final_spread"] == pytest.approx(math.sqrt(2) * (19 * 0.15 + 2.85) / 20 / 10)
    spread = clustered(spread=0.0)[:, :, -1]  # one distinct spot per skill
    assert maze_metrics.final_state_modes(spread)["final_modes"] >= 9


def test_trajectory_metrics_final_coverage_definition():
    tr = clustered(spread=0.0)
    m = maze_metrics.trajectory_metrics(tr, "square_a", seed=0)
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
    got = [maze_metrics.corner_share(p[None], "square_a") for p in pts]
    assert got == [1.0, 1.0, 0.0, 0.0, 0.0]
    assert maze_metrics.corner_share(pts, "square_a") == pytest.approx(2 / 5)


def test_mmd_of_places_matches_enumeration_and_prefers_tight_spots():
    for G in (1, 2, 5, 10):
        assert maze_metrics.mmd_of_places(G, 0.0) == pytest.approx(places_mmd_exact(G), abs=2e-3)  # MC sd ~3e-4
    tight = [maze_metrics.mmd_of_places(G, 0.03) for G in (1, 2, 4, 10)]
    spread = [maze_metrics.mmd_of_places(G, 0.27) for G in (1, 2, 4, 10)]
    assert tight == sorted(tight) and spread == sorted(spread)  # more spots: more MMD
    assert all(t > s for t, s in zip(tight[1:], spread[1:], strict=True))  # tighter spots: more MMD


def mock_median(summary, method):
    cov = {s: per["coverage_all_0.5"] for s, per in summary["per_seed"][f"square_a/{method}"].items()}
    return min(cov, key=lambda s: (cov[s], s))  # two seeds: the lower one


def test_median_seed_is_the_middle_coverage():
    def m(*covs, seeds=None):
        return {s: {"coverage_all_0.5": c} for s, c in zip(seeds or range(len(covs)), covs, strict=True)}

    assert maze_figures.median_seed(m(0.5, 0.9, 0.7)) == 2
    assert maze_figures.median_seed(m(0.1, 0.4, 0.3, 0.2)) == 3  # even count: the lower middle one (0.2)
    assert maze_figures.median_seed(m(0.4, 0.4, seeds=[7, 3])) == 3  # a tie goes to the lower seed
    assert maze_figures.median_seed(m(0.8, seeds=[5])) == 5


@pytest.mark.slow
def test_report_writes_tables_figures_and_summary_from_trajectories(tmp_path):
    src, out = tmp_path / "src", tmp_path / "out"
    for s in (0, 1):
        write_run(src, "square_a", "husd", s, clustered(seed=s))
        write_run(src, "square_a", "cic", s, maze_env.random_walk("square_a", 200, 50, seed=s).reshape(10, 20, 51, 2))
        write_run(src, "square_a", "husd_lambda100", s, clustered(seed=s + 5))
    other = maze_study.OTHER_BATCH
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
    head = text.split(f"### Headline: 10 skills, both mazes, batch {maze_study.STUDY_BATCH}")[1].split("###")[0]
    husd = agg["square_a/husd"]
    assert (f"| HUSD | 2, - | {husd['coverage_all_0.5'][0]:.2f} ± {husd['coverage_all_0.5'][1]:.2f} | 1.00 ± 0.00 |"
            in head) and "| MOSS | -, - | - |" in head  # seeds per maze; a method without runs shows dashes
    batch = text.split("### Batch size on square_a")[1]
    study = maze_study.STUDY_BATCH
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
    # the comparisons: those whose two groups both ran, by the verdict rule, each a row of tables.md
    comps = {c["name"]: c for c in summary["comparisons"]}
    assert comps["square_a final-state accuracy: HUSD vs CIC"]["verdict"] == "ahead"  # clusters against random walks
    assert comps["square_a final-state accuracy: HUSD vs CIC"]["seeds"] == [2, 2]
    assert "square_a coverage: uniform random actions vs HUSD" in comps
    assert not any("lambda" in name for name in comps)  # no lambda-0 run to set the others against
    assert {n for n in comps if n.startswith("square_tree")} == {  # the tree holds only 30-skill runs
        "square_tree coverage: uniform random actions, 30 skills vs HUSD, 30 skills"}
    for c in summary["comparisons"]:
        assert "| " + " | ".join(maze_report.comparison_cells(c).values()) + " |" in text
    saved = json.loads((out / "summary.json").read_text())
    assert saved["comparisons"][0]["verdict"] == summary["comparisons"][0]["verdict"] and saved["rule"] in text
    assert "with 2 seeds, the seed of lower coverage" in text  # the caption names the seed shown of two
    # the standard error is that of the two seeds
    per = summary["per_seed"]["square_a/cic"]
    v = [per[0]["coverage_all_0.5"], per[1]["coverage_all_0.5"]]
    assert agg["square_a/cic"]["coverage_all_0.5"][1] == pytest.approx(np.std(v, ddof=1) / math.sqrt(2))


@pytest.mark.slow
def test_runs_from_before_the_core_fix_are_refused_or_marked(tmp_path, monkeypatch):
    drawn = []  # the figures are drawn by test_report_writes_tables_figures_and_summary_from_trajectories; here:
    # only that each would be drawn
    monkeypatch.setattr(maze_figures, "figure", lambda panels, ncols, path, caption: drawn.append(path.name))
    src = tmp_path / "src"
    before = subprocess.run(["git", "rev-parse", maze_study.CORE_FIX + "~1"], cwd=maze_study.ROOT,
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
    assert "figure_methods.png" in drawn and "figure_methods_seeds.png" in drawn
    assert not maze_metrics.trained_before_core_fix(maze_study.CORE_FIX)
    assert maze_metrics.trained_before_core_fix(before)


def test_runs_at_another_batch_than_their_place_in_the_grid_are_refused(tmp_path):
    study, other = maze_study.STUDY_BATCH, maze_study.OTHER_BATCH
    assert maze_study.expected_batch("cic") == study and maze_study.expected_batch(f"cic_batch{other}") == other
    assert maze_study.expected_batch("husd_lambda100") == study and maze_study.expected_batch("dads") is None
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
        maze_study.replace_atomically(path, half_write)
    assert path.read_text() == "old, whole" and sorted(tmp_path.iterdir()) == [path]
    maze_study.replace_atomically(path, lambda tmp: tmp.write_text("new, whole"))
    assert path.read_text() == "new, whole" and sorted(tmp_path.iterdir()) == [path]


def test_report_refuses_missing_runs_and_bad_flags_in_one_line(tmp_path, capsys):
    with pytest.raises(FileNotFoundError, match="no finished runs"):
        maze_report.report(tmp_path, tmp_path / "out")
    with pytest.raises(SystemExit, match="no finished runs"):  # the command line says it without a traceback
        maze_report.main(["--runs-from", str(tmp_path), "--out", str(tmp_path / "out")])
    capsys.readouterr()
    # a usage error: exit status 2 and one line on stderr; the folders are temporary, so that without the
    # check the report would fail on them (another message) rather than rebuild results/maze in place
    with pytest.raises(SystemExit) as e:
        maze_report.main(["--workers", "0", "--runs-from", str(tmp_path), "--out", str(tmp_path / "out")])
    assert e.value.code == 2 and "error: --workers must be >= 1, got 0" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
    write_run(tmp_path / "a", "nowhere", "husd", 0, clustered())
    with pytest.raises(ValueError, match="not a maze layout"):
        maze_report.report(tmp_path / "a", tmp_path / "out")
    bad = tmp_path / "b" / "square_a" / "husd" / "seedX" / "trajectories.npz"
    bad.parent.mkdir(parents=True)
    bad.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="seed<k>"):
        maze_report.report(tmp_path / "b", tmp_path / "out")


def test_study_grid_is_24_runs_per_seed_with_their_flags_and_batch():
    runs = maze_study.study_runs([0, 1, 2])
    # 5 methods x 2 mazes, 6 lambdas (the default, 15, is the husd run), 3 with 30 skills, 5 at the other batch
    assert len(runs) == 3 * (10 + 6 + 3 + 5)
    assert next(r for r in runs if r.method == "moss_30skills").flags == ("--skill-dim", "60")
    names = {(r.maze, r.method) for r in runs}
    assert ("square_a", "husd_lambda100000") in names and ("square_a", "husd_lambda10") in names
    assert ("square_tree", "cic_30skills") in names
    assert [r.seed for r in runs[:24]] == [0] * 24  # seed 0 of every panel first
    assert ("square_tree", "moss") in names and next(r for r in runs if r.method == "moss").script == "moss_ddpg.py"
    study, other = maze_study.STUDY_BATCH, maze_study.OTHER_BATCH
    assert {study, other} == {128, 256}
    assert maze_study.SCRIPT_BATCH == husd_ddpg.resolve(husd_ddpg.Args())[0].batch_size  # the maze default
    assert ("square_a", f"cic_batch{other}") in names
    flags = {b: () if b == maze_study.SCRIPT_BATCH else ("--batch-size", str(b)) for b in (study, other)}
    assert next(r for r in runs if r.method == f"cic_batch{other}").flags == flags[other]
    assert next(r for r in runs if r.method == "cic").flags == flags[study]  # every study run at one batch
    assert next(r for r in runs if r.method == "husd_lambda100").flags == ("--mmd-lambda", "100", *flags[study])
    assert {r.script for r in runs} == set(maze_study.SCRIPTS.values())
    # the large-lambda investigation is launched only when named; its reward scale is 15 / lambda
    assert not any("rescaled" in r.method for r in runs)
    extra = maze_study.study_runs([0], ("large_lambda",))
    assert [(r.method, r.flags) for r in extra] == [
        ("husd_lambda10000_rescaled", ("--mmd-lambda", "10000", "--intrinsic-reward-scale", "0.0015")),
        ("husd_lambda100000_rescaled", ("--mmd-lambda", "100000", "--intrinsic-reward-scale", "0.00015")),
        ("husd_lambda10000_rescaled_rawspace",
         ("--mmd-lambda", "10000", "--intrinsic-reward-scale", "0.0015", "--mmd-space", "raw")),
        ("husd_lambda10000_rescaled_batch256",
         ("--mmd-lambda", "10000", "--intrinsic-reward-scale", "0.0015", "--batch-size", "256")),
        ("husd_lambda10000_rescaled_noise005",
         ("--mmd-lambda", "10000", "--intrinsic-reward-scale", "0.0015", "--stddev", "0.05"))]
    cfg = maze_study.resolved_config(extra[2])
    assert (cfg["intrinsic_reward_scale"], cfg["mmd_lambda"], cfg["mmd_space"]) == (0.0015, 10000, "raw")
    assert maze_study.resolved_config(extra[4])["stddev"] == 0.05


def test_training_scalars_keep_the_last_value_of_a_step_logged_twice(tmp_path):
    from torch.utils.tensorboard import SummaryWriter

    for values in ({1000: 0.5, 2000: 0.7}, {2000: 0.8, 3000: 0.9}):  # a run, then its resume from step 1000
        w = SummaryWriter(str(tmp_path))
        for step, v in values.items():
            w.add_scalar("charts/r_mmd", v, step)
            w.add_scalar("charts/not_kept", v, step)
        w.close()
    rows = maze_study.training_scalars(tmp_path).splitlines()
    assert rows[0] == "tag,step,value"
    assert rows[1:] == ["charts/r_mmd,1000,0.5", "charts/r_mmd,2000,0.8", "charts/r_mmd,3000,0.9"]


@pytest.mark.slow
def test_launch_skips_done_runs_and_records_failure(tmp_path):
    runs_dir, out = tmp_path / "runs", tmp_path / "out"
    tiny = ("--num-train-frames", "300", "--num-seed-frames", "100", "--batch-size", "32", "--hidden-dim", "16",
            "--num-eval-trajectories", "4")
    run = maze_study.Run("square_a", "cic", 0)
    assert maze_study.launch(run, runs_dir, out, False, tiny) == "done"
    assert (out / "square_a" / "cic" / "seed0" / "trajectories.npz").exists()
    assert maze_study.launch(run, runs_dir, out, False, tiny) == "skipped"
    broken = maze_study.Run("square_a", "husd", 0, ("--mmd-lambda", "-1"))
    assert maze_study.launch(broken, runs_dir, out, False, tiny) == "failed"
    info = json.loads((runs_dir / "square_a" / "husd" / "seed0" / "failed.json").read_text())
    assert info["returncode"] != 0 and any("mmd-lambda" in line for line in info["log_tail"])
    assert maze_study.launch(broken, runs_dir, out, False, tiny) == "failed"  # not retried by default
    fixed = maze_study.Run("square_a", "husd", 0)
    assert maze_study.launch(fixed, runs_dir, out, True, tiny) == "done"
    assert not (runs_dir / "square_a" / "husd" / "seed0" / "failed.json").exists()


@pytest.mark.slow
def test_adopt_checks_the_settings_before_copying(tmp_path):
    made, runs_dir, out = tmp_path / "made", tmp_path / "runs", tmp_path / "out"
    tiny = ("--num-train-frames", "300", "--num-seed-frames", "100", "--batch-size", "32", "--hidden-dim", "16",
            "--num-eval-trajectories", "4")
    assert maze_study.launch(maze_study.Run("square_a", "husd", 1, ("--mmd-lambda", "100")), made, out, False,
                              tiny) == "done"
    src = made / "square_a" / "husd" / "seed1"
    with pytest.raises(ValueError, match="num_train_frames = 300 there, 125000 here"):
        maze_study.adopt(src, "square_a/husd_lambda100/seed1", runs_dir, out)  # not the study's budget
    with pytest.raises(ValueError, match="mmd_lambda = 100.0 there, 15.0 here"):
        maze_study.adopt(src, "square_a/husd/seed1", runs_dir, out, tiny)
    with pytest.raises(ValueError, match="not a run of the study"):
        maze_study.adopt(src, "square_a/husd_lambda7/seed1", runs_dir, out, tiny)
    assert not runs_dir.exists()  # nothing copied on a mismatch
    cfg = json.loads((src / "config.json").read_text())
    del cfg["intrinsic_reward_scale"]  # as a run made before the flag existed: it reads as the default
    (src / "config.json").write_text(json.dumps(cfg))
    run = maze_study.adopt(src, "square_a/husd_lambda100/seed1", runs_dir, out, tiny)
    dest = runs_dir / run.rel
    assert (dest / "done.json").read_text() == (src / "done.json").read_text()
    assert json.loads((dest / "adopted_from.json").read_text())["source"] == str(src.resolve())  # outside the project
    assert maze_study.project_path(maze_study.ROOT / "runs" / "x") == "runs/x"  # inside: relative
    assert (out / run.rel / "trajectories.npz").exists()
    assert maze_study.launch(run, runs_dir, out, False, tiny) == "skipped"  # the launcher takes it as done
    with pytest.raises(FileExistsError):
        maze_study.adopt(src, "square_a/husd_lambda100/seed1", runs_dir, out, tiny)
    (src / "done.json").unlink()
    with pytest.raises(FileNotFoundError, match="only a finished run"):
        maze_study.adopt(src, "square_a/husd_lambda100/seed2", runs_dir, out, tiny)


def test_launch_lock_keeps_two_launchers_apart(tmp_path):
    import os
    import subprocess
    import sys
    run = maze_study.Run("square_a", "cic", 0)
    run_dir = tmp_path / "runs" / run.rel
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        run_dir.mkdir(parents=True)
        (run_dir / "launch.lock").write_text(f"{holder.pid}\n")  # a live launcher holds the run
        assert maze_study.launch(run, tmp_path / "runs", tmp_path / "out", False, ("--bad-flag",)) == "busy"
        assert not (run_dir / "failed.json").exists() and (run_dir / "launch.lock").exists()
        assert maze_study.run_state(run, tmp_path / "runs") == "training"
    finally:
        holder.kill()
        holder.wait()
    assert runlock.take_lock(run_dir)  # its launcher died: the stale lock is taken over
    assert (run_dir / "launch.lock").read_text().strip() == str(os.getpid())
    assert not runlock.take_lock(run_dir)  # now held by this live process
    (run_dir / "launch.lock").unlink()
    (run_dir / "checkpoint.pt").write_bytes(b"not a checkpoint")
    assert maze_study.run_state(run, tmp_path / "runs").startswith("interrupted, unreadable checkpoint")
    assert maze_study.run_state(maze_study.Run("square_a", "cic", 1), tmp_path / "runs") == "not started"
    (run_dir / "done.json").write_text("{}")
    assert maze_study.run_state(run, tmp_path / "runs") == "done"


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


def usage_error(capsys, argv: list[str]) -> str:
    """The one line of stderr that maze_report.main prints for `argv`, after checking its exit status (2)."""
    with pytest.raises(SystemExit) as e:
        maze_report.main(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2 and err.count("\n") == 1 and err.startswith("error: "), err
    return err


def test_command_line_errors_are_one_line_and_say_what_is_allowed(tmp_path, capsys):
    where = ["--runs-dir", str(tmp_path / "runs"), "--out", str(tmp_path / "out")]
    assert "got [0, 0]" in usage_error(capsys, ["--seeds", "0", "0", *where])
    assert "--seeds must be distinct non-negative integers, got [-1]" in usage_error(capsys, ["--seeds=-1", *where])
    assert "got []" in usage_error(capsys, ["--seeds", *where])
    assert "--part needs at least one of core, tree30, lambda, batch, large_lambda" in usage_error(
        capsys, ["--part", *where])
    assert "--num-train-frames must be >= 1, got 0" in usage_error(capsys, ["--num-train-frames", "0", *where])
    assert "the study's methods are [" in usage_error(capsys, ["--launch", "--methods", "dads", *where])
    with pytest.raises(SystemExit) as e:  # tyro's own check of a choice names the allowed ones
        maze_report.main(["--part", "cores", *where])
    err = capsys.readouterr().err  # (a box of wrapped lines)
    assert e.value.code == 2 and "invalid choice 'cores' for argument '--part'" in err and "'large_lambda'" in err
    assert not (tmp_path / "out").exists() and not (tmp_path / "runs").exists()


def test_help_shows_the_description_and_each_default_once(capsys):
    with pytest.raises(SystemExit) as e:
        maze_report.main(["--help"])
    out = capsys.readouterr().out
    assert e.value.code == 0
    title = maze_report.__doc__.splitlines()[0]
    assert out.count(title) == 1 and out.count("python -m tools.maze_report --launch ") == 1
    n_fields = len(maze_report.Args.__dataclass_fields__)
    assert out.count("(default:") == n_fields  # each field's default, once, in tyro's words
    assert f"commit {maze_study.CORE_FIX[:7]}" in out  # --allow-stale names the core fix
    assert "--adopt SRC RUN" in out


def test_the_flags_choices_are_the_grids():
    hints = typing.get_type_hints(maze_report.Args)
    assert typing.get_args(typing.get_args(hints["part"])[0]) == maze_study.PARTS + maze_study.EXTRA_PARTS
    assert typing.get_args(typing.get_args(hints["mazes"])[0]) == maze_study.MAZES
    assert maze_report.Args().part == maze_study.PARTS and maze_report.Args().mazes == maze_study.MAZES


def test_status_and_adopt_from_the_command_line(tmp_path, capsys):
    maze_report.main(["--status", "--seeds", "1", "--part", "core", "--mazes", "square_a", "--runs-dir", str(tmp_path)])
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines[:-1]] == [f"square_a/{m}/seed1" for m in maze_study.SCRIPTS]
    assert all(line.endswith(" not started") for line in lines[:-1]) and lines[-1] == f"0/5 runs done under {tmp_path}"
    maze_report.main(["--status", "--seeds", "1", "--part", "core", "--methods", "cic", "apt", "--runs-dir",
                      str(tmp_path)])  # --methods narrows --status as it narrows --launch
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines[:-1]] == [f"{z}/{m}/seed1" for z in maze_study.MAZES
                                                        for m in maze_study.SCRIPTS if m in ("cic", "apt")]
    assert lines[-1] == f"0/4 runs done under {tmp_path}"
    with pytest.raises(SystemExit, match="not a run of the study"):  # --adopt SRC RUN: two values
        maze_report.main(["--adopt", str(tmp_path), "square_a/husd_lambda7/seed1", "--runs-dir", str(tmp_path),
                          "--out", str(tmp_path)])


def test_rounded_keeps_ten_significant_digits():
    got = maze_report.rounded({"a": [np.float64(0.21551895697698784), 2, True], "b": {"c": 1 / 3}})
    assert got == {"a": [0.215518957, 2, True], "b": {"c": 0.3333333333}}


SUMMARY = maze_study.OUT / "summary.json"


def test_committed_maze_verdicts_do_not_hang_on_the_bootstrap_seed():
    """The committed study's comparisons have the same verdicts for bootstrap seeds 0-4, and summary.json holds
    what the code computes from its per-seed values."""
    saved = json.loads(SUMMARY.read_text())
    per_seed = {k: {int(s): v for s, v in seeds.items()} for k, seeds in saved["per_seed"].items()}
    want = [(c["name"], c["verdict"]) for c in saved["comparisons"]]
    for seed in range(5):
        comps = maze_metrics.comparisons(per_seed, saved["reps"], seed)
        assert [(c["name"], c["verdict"]) for c in comps] == want, f"bootstrap seed {seed}"
        if seed == saved["comparison_seed"]:  # (from per-seed values rounded to 10 digits: equal to about 1e-9)
            for got, c in zip(comps, saved["comparisons"], strict=True):
                assert got == {**c, "difference": pytest.approx(c["difference"], rel=1e-8, abs=1e-12),
                               "improvement": pytest.approx(c["improvement"], rel=1e-8, abs=1e-12)}
