"""maze_env.py: geometry against the layout data, dynamics against a brute-force segment-intersection
reference, containment (property tests and adversarial corner cases), the env API, metrics, files."""

import json

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings
from hypothesis import strategies as st

import maze_env as me

NAMES = list(me.LAYOUTS)


# ------------------------------------------------------------------------------------------------
# Geometry
# ------------------------------------------------------------------------------------------------
def test_all_eight_layouts_are_shipped():
    assert NAMES == ["square_a", "square_b", "square_c", "square_d", "square_tree", "square_corridor",
                     "square_large", "square_bottleneck"]


@pytest.mark.parametrize("name", NAMES)
def test_every_free_space_boundary_is_a_wall(name):
    lay = me.LAYOUTS[name]
    raw = json.loads(me.LAYOUTS_FILE.read_text())[name]
    assert lay.cells.shape == (len(raw["cells"]), 2) and lay.walls.shape == (len(raw["walls"]), 2, 2)
    np.testing.assert_array_equal(lay.start, raw["start_cell"])
    walls = {tuple(sorted(map(tuple, w))) for w in lay.walls.tolist()}
    cells = set(map(tuple, lay.cells.tolist()))
    for cx, cy in cells:
        sides = {(1, 0): ((cx + .5, cy - .5), (cx + .5, cy + .5)), (-1, 0): ((cx - .5, cy - .5), (cx - .5, cy + .5)),
                 (0, 1): ((cx - .5, cy + .5), (cx + .5, cy + .5)), (0, -1): ((cx - .5, cy - .5), (cx + .5, cy - .5))}
        for (dx, dy), seg in sides.items():
            if (cx + dx, cy + dy) not in cells:
                assert tuple(sorted(seg)) in walls, f"{name}: open edge {seg} next to cell {(cx, cy)}"
    assert lay.contains(lay.start) and lay.action_range == 0.95


def test_contains_matches_cell_definition():
    lay = me.LAYOUTS["square_a"]
    assert lay.contains(np.array([0.0, 0.0])) and lay.contains(np.array([0.5, 0.5]))  # a corner of a cell
    assert not lay.contains(np.array([1.0, -1.0]))  # cell (1, -1) is not free in square_a
    assert not lay.contains(np.array([0.0, 0.6]))  # above the maze


# ------------------------------------------------------------------------------------------------
# Dynamics against a brute-force reference
# ------------------------------------------------------------------------------------------------
def reference_step(lay, p, a):
    """Scalar reference: exact intersection of the move with every wall segment (closed), stop
    PULLBACK before the earliest one, slide along it, at most MAX_HITS times."""
    p = np.array(p, dtype=float)
    d = np.clip(a, -1, 1) * lay.action_range
    for _ in range(me.MAX_HITS):
        best = None
        for (ax, ay), (bx, by) in lay.walls:
            e = np.array([bx - ax, by - ay])
            den = d[0] * e[1] - d[1] * e[0]
            if den == 0:
                continue  # parallel: sliding along a wall never crosses it
            w = np.array([ax, ay]) - p
            t = (w[0] * e[1] - w[1] * e[0]) / den
            u = (w[0] * d[1] - w[1] * d[0]) / den
            if 0 <= t <= 1 and -1e-9 <= u <= 1 + 1e-9 and (best is None or t < best[0]):
                best = (t, 0 if ax == bx else 1, ax if ax == bx else ay)
        if best is None:
            return p + d
        t, axis, c = best
        p = p + t * d
        p[axis] = c - np.sign(d[axis]) * me.PULLBACK
        d = (1 - t) * d
        d[axis] = 0.0
        if not d.any():
            return p
    return p


@pytest.mark.parametrize("name", ["square_a", "square_tree", "square_bottleneck"])
def test_dynamics_match_brute_force_segment_intersection(name):
    lay = me.LAYOUTS[name]
    rng = np.random.default_rng(0)
    cells = lay.cells[rng.integers(len(lay.cells), size=2000)]
    p = cells + rng.uniform(-0.49, 0.49, size=(2000, 2))
    a = rng.uniform(-1.3, 1.3, size=(2000, 2))
    got = me.step_batch(lay, p, a)
    ref = np.array([reference_step(lay, pi, ai) for pi, ai in zip(p, a, strict=True)])
    np.testing.assert_allclose(got, ref, atol=1e-9)
    hits = np.abs(got - (p + np.clip(a, -1, 1) * 0.95)).max(1) > 1e-9
    assert 0.1 < hits.mean() < 0.9  # both free moves and wall contacts were exercised


def test_free_move_and_zero_move_and_clipping():
    lay = me.LAYOUTS["square_a"]
    p = np.array([[0.0, 0.0], [0.0, -2.0], [0.0, -2.0]])
    a = np.array([[0.0, 0.0], [0.0, 1.0], [0.0, 1e6]])
    got = me.step_batch(lay, p, a)
    np.testing.assert_allclose(got[0], [0.0, 0.0])
    np.testing.assert_allclose(got[1], [0.0, -1.05])  # free: column x = 0 is open from y = -4 to 0
    np.testing.assert_allclose(got[2], got[1])  # 1e6 is clipped to 1
    np.testing.assert_array_equal(p[0], [0.0, 0.0])  # inputs are not modified


def test_slide_along_a_wall():
    lay = me.LAYOUTS["square_a"]
    # from (0, -0.2) moving right-down: the wall x = 0.5 (cells (1, -1), (1, 0) are not free) stops x,
    # the downward motion continues along it
    got = me.step_batch(lay, np.array([[0.0, -0.2]]), np.array([[1.0, -1.0]]))[0]
    assert got[0] == pytest.approx(0.5 - me.PULLBACK) and got[1] == pytest.approx(-0.2 - 0.95)


# ------------------------------------------------------------------------------------------------
# Containment: property tests and adversarial cases
# ------------------------------------------------------------------------------------------------
def points_in(lay, rng, n):
    return lay.cells[rng.integers(len(lay.cells), size=n)] + rng.uniform(-0.5, 0.5, size=(n, 2))


@settings(max_examples=60, deadline=None)
@given(name=st.sampled_from(NAMES), seed=st.integers(0, 2**32 - 1),
       scale=st.sampled_from([1.0, 1.5, 1e3]))
def test_property_agents_never_leave_the_cells(name, seed, scale):
    lay = me.LAYOUTS[name]
    rng = np.random.default_rng(seed)
    p = points_in(lay, rng, 500)
    for _ in range(20):
        a = rng.uniform(-scale, scale, size=(500, 2))
        if rng.random() < 0.5:  # maximal moves: the corners of the action box
            a = np.sign(a)
        p = me.step_batch(lay, p, a)
        assert lay.contains(p).all()


@given(cell=st.integers(0, 10**6), ox=st.floats(-0.5, 0.5), oy=st.floats(-0.5, 0.5),
       ax=st.floats(-1, 1), ay=st.floats(-1, 1), name=st.sampled_from(NAMES))
@settings(max_examples=300, deadline=None)
def test_property_single_moves_stay_inside(cell, ox, oy, ax, ay, name):
    lay = me.LAYOUTS[name]
    p = lay.cells[cell % len(lay.cells)] + np.array([ox, oy])
    got = me.step_batch(lay, p[None], np.array([[ax, ay]]))
    assert lay.contains(got).all()


def wall_points(lay):
    """Points on every wall: both end points (corners) and the midpoint."""
    pts = np.concatenate([lay.walls[:, 0], lay.walls[:, 1], lay.walls.mean(1)])
    return np.unique(pts, axis=0)


DIRECTIONS = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1], [1, 0], [-1, 0], [0, 1], [0, -1]], dtype=float)


@pytest.mark.parametrize("name", NAMES)
def test_adversarial_diagonal_moves_through_every_wall_corner(name):
    lay = me.LAYOUTS[name]
    corners = np.unique(np.concatenate([lay.walls[:, 0], lay.walls[:, 1]]), axis=0)
    starts, acts = [], []
    for v in corners:
        for sx, sy in DIRECTIONS[:4]:
            for frac in (0.1, 0.3, 0.475):  # the move passes exactly through the corner v
                p = v - frac * np.array([sx, sy])
                if lay.contains(p):
                    starts.append(p)
                    acts.append(np.array([sx, sy]))  # |d| = 0.95 per axis: the corner lies on the path
    p, a = np.array(starts), np.array(acts)
    assert len(p) > 0
    for _ in range(3):
        p = me.step_batch(lay, p, a)
        assert lay.contains(p).all()


@pytest.mark.parametrize("name", NAMES)
def test_adversarial_moves_that_start_on_a_wall(name):
    lay = me.LAYOUTS[name]
    pts = wall_points(lay)
    pts = pts[lay.contains(pts)]
    p = np.repeat(pts, len(DIRECTIONS), axis=0)
    a = np.tile(DIRECTIONS, (len(pts), 1))
    for scale in (1.0, 0.5, 1e-12):
        got = me.step_batch(lay, p, a * scale)
        assert lay.contains(got).all()


def test_long_random_walks_stay_inside_every_layout():
    for name in NAMES:
        tr = me.random_walk(name, 500, 400, seed=3)
        assert me.LAYOUTS[name].contains(tr).all(), name


# ------------------------------------------------------------------------------------------------
# The environment
# ------------------------------------------------------------------------------------------------
def test_env_passes_gymnasium_checker_and_is_registered():
    check_env(me.MazeEnv("square_tree"), skip_render_check=True)
    env = gym.make("Maze-square_a-v0")
    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == (2,)
    np.testing.assert_array_equal(obs, [0.0, 0.0])


def test_truncation_after_50_steps_and_zero_reward():
    env = me.MazeEnv("square_a")
    env.reset(seed=0)
    for t in range(50):
        _, r, term, trunc, _ = env.step(env.action_space.sample())
        assert r == 0.0 and not term and trunc == (t == 49)


def test_seeded_random_start_is_reproducible_and_inside_the_start_cell():
    env = me.MazeEnv("square_a", random_start=True)
    a, _ = env.reset(seed=123)
    b, _ = env.reset(seed=123)
    c, _ = env.reset(seed=124)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c) and (np.abs(a) <= 0.45 + 1e-7).all()


def test_render_draws_walls_and_agent():
    env = me.MazeEnv("square_a", render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img.dtype == np.uint8 and img.shape == (160, 160, 3)
    assert (img == 0).all(-1).any() and (img == (220, 30, 30)).all(-1).any()


@pytest.mark.parametrize("call,match", [
    (lambda: me.MazeEnv("square_z"), "allowed: square_a"),
    (lambda: me.step_batch("nope", np.zeros((1, 2)), np.zeros((1, 2))), "unknown maze layout"),
    (lambda: me.MazeEnv().step(np.zeros(3)), r"shape \(2,\)"),
    (lambda: me.step_batch("square_a", np.zeros((2, 2)), np.zeros((3, 2))), r"shape \(N, 2\)"),
    (lambda: me.step_batch("square_a", np.zeros((1, 2)), np.array([[np.nan, 0.0]])), "finite"),
    (lambda: me.step_batch("square_a", np.zeros((1, 2)), np.array([[np.inf, 0.0]])), "finite"),
    (lambda: me.step_batch("square_a", np.array([[1.0, -1.0]]), np.zeros((1, 2))), "inside the free cells"),
    (lambda: me.MazeEnv(action_range=1.5), "action_range"),
    (lambda: me.MazeEnv(render_mode="human"), "render_mode"),
])
def test_bad_input_raises_clear_errors(call, match):
    with pytest.raises(ValueError, match=match):
        call()


# ------------------------------------------------------------------------------------------------
# Metrics
# ------------------------------------------------------------------------------------------------
def test_coverage_counts_free_bins_only():
    lay = me.LAYOUTS["square_a"]
    assert me.coverage(lay.start, lay) == pytest.approx(1 / (4 * len(lay.cells)))  # one 0.5-bin of 68
    centres = lay.cells.astype(float)
    quarter = np.concatenate([centres + o for o in ([.25, .25], [.25, -.25], [-.25, .25], [-.25, -.25])])
    assert me.coverage(quarter, lay) == 1.0
    assert me.coverage(centres, lay, bin_size=1.0) == 1.0


def test_random_walk_coverage_is_a_fraction_that_grows_with_steps():
    short = me.coverage(me.random_walk("square_tree", 20, 10, seed=0), "square_tree", 0.1)
    long = me.coverage(me.random_walk("square_tree", 20, 200, seed=0), "square_tree", 0.1)
    assert 0 < short < long <= 1


def synthetic(K=10, M=20, T=50, separated=True, seed=0):
    """Skill k runs along the ray at angle 2 pi k / K (separated) or every skill sits at the origin."""
    rng = np.random.default_rng(seed)
    angle = 2 * np.pi * np.arange(K) / K
    ray = np.stack([np.cos(angle), np.sin(angle)], -1)[:, None, None, :]  # (K, 1, 1, 2)
    base = 3 * np.linspace(0, 1, T + 1)[None, None, :, None] * ray if separated else np.zeros((1, 1, T + 1, 2))
    return base + 0.01 * rng.normal(size=(K, M, T + 1, 2))


@pytest.mark.parametrize("classifier", ["knn", "logistic"])
def test_discriminability_perfect_for_separated_and_chance_for_identical(classifier):
    res = me.skill_discriminability(synthetic(), classifier=classifier)
    assert res["final_state_accuracy"] == 1.0 and res["trajectory_accuracy"] == 1.0 and res["chance"] == 0.1
    same = np.repeat(synthetic(K=1, separated=False), 10, axis=0)  # every skill has the same trajectories
    res = me.skill_discriminability(same, classifier=classifier)
    assert res["final_state_accuracy"] == pytest.approx(0.1) and res["trajectory_accuracy"] == pytest.approx(0.1)
    noise = synthetic(separated=False, seed=1)  # i.i.d. across skills: near chance
    assert me.skill_discriminability(noise, classifier=classifier)["final_state_accuracy"] < 0.3


def test_discriminability_errors():
    with pytest.raises(ValueError, match="shape"):
        me.skill_discriminability(np.zeros((10, 20, 2)))
    with pytest.raises(ValueError, match="classifier"):
        me.skill_discriminability(synthetic(), classifier="svm")


# ------------------------------------------------------------------------------------------------
# Trajectory files and figures
# ------------------------------------------------------------------------------------------------
def test_trajectory_file_roundtrip_and_errors(tmp_path):
    pos = synthetic(K=3, M=4, T=5).astype(np.float32)
    path = tmp_path / "run" / "trajectories.npz"
    me.save_trajectories(path, pos, np.eye(3), positions_det=pos[:, :1], layout="square_a", seed=0)
    data = me.load_trajectories(path)
    np.testing.assert_array_equal(data["positions"], pos)
    assert data["positions_det"].shape == (3, 1, 6, 2) and data["meta"] == {"layout": "square_a", "seed": 0}
    assert [p.name for p in path.parent.iterdir()] == ["trajectories.npz"]
    with pytest.raises(FileNotFoundError):
        me.load_trajectories(tmp_path / "missing.npz")
    (tmp_path / "bad.npz").write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="not a readable"):
        me.load_trajectories(tmp_path / "bad.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(2))
    with pytest.raises(ValueError, match="lacks"):
        me.load_trajectories(tmp_path / "other.npz")
    with pytest.raises(ValueError, match="one skill row"):
        me.save_trajectories(tmp_path / "x.npz", pos, np.eye(2))


@pytest.mark.parametrize("K", [4, 30])
def test_plot_trajectories_writes_a_png(tmp_path, K):
    tr = me.random_walk("square_tree", K * 3, 50, seed=0).reshape(K, 3, 51, 2)
    path = tmp_path / "skills.png"
    me.plot_trajectories(tr, np.eye(K), "square_tree", path, title="random")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 5000
