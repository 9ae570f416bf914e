"""The 2D continuous maze of Campos et al. 2020 (EDL), used by the HUSD paper (Sec. 4.1), with its
metrics and figures.

- `LAYOUTS`: 8 layouts (`square_a`, ..., `square_bottleneck`) from `maze_layouts.json` beside this file.
- `MazeEnv`: a gymnasium env, registered as `Maze-<layout>-v0`; observation (x, y), action in [-1, 1]^2
  scaled by the layout's action range, 50-step episodes, reward 0.
- `step_batch`: the dynamics for N agents at once (numpy); the env uses it too.
- `coverage`, `skill_discriminability`, `plot_trajectories`, `save_trajectories`, `load_trajectories`.

Walls are unit segments on the half-integer grid (cells are unit squares around integer centres). A
move from p to p + d is intersected exactly with the grid lines it crosses (at most one vertical and
one horizontal line, since |dx|, |dy| <= 0.95 < 1); a wall there stops the agent `PULLBACK` before it,
drops the perpendicular component and lets the rest of the motion slide along the wall, for at most
`MAX_HITS` hits per step. Wall end points count as wall (closed segments, with a 1e-9 tolerance), so a
move through a corner is blocked; the agent never leaves the union of the cells (property-tested).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

PULLBACK = 1e-3
"""Distance kept from a wall after a hit."""
MAX_HITS = 4
"""Wall contacts resolved per step; motion left after that is dropped."""
_TOL = 1e-9
"""Tolerance for a crossing point on a wall end point (end points are part of the wall)."""
LAYOUTS_FILE = Path(__file__).resolve().parent / "maze_layouts.json"
TRAJECTORY_KEYS = ("positions", "skills")


@dataclass(frozen=True)
class Layout:
    """A maze: unit cells around integer centres, unit walls on the half-integer grid."""

    name: str
    cells: np.ndarray
    """(C, 2) int, centres of the free unit cells."""
    walls: np.ndarray
    """(W, 2, 2) float, wall segments [[x0, y0], [x1, y1]]."""
    bounds: np.ndarray
    """(2, 2) float, [[x_min, x_max], [y_min, y_max]]."""
    start: np.ndarray
    """(2,) float, centre of the start cell."""
    action_range: float
    """Largest displacement per axis and step (actions in [-1, 1] are multiplied by it)."""
    goal_cells: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))
    """(G, 2) int, the goal cells of the original EDL task (unused for skill discovery)."""
    # Grids derived from cells and walls (see `_build_grids`):
    free: np.ndarray = field(init=False, repr=False)
    """(nx, ny) bool, free[i, j]: the cell centred at (x_min + 0.5 + i, y_min + 0.5 + j) is free."""
    vwall: np.ndarray = field(init=False, repr=False)
    """(nx + 1, ny + 2) bool, vwall[i, j + 1]: a wall on x = x_min + i for y in [y_min + j, y_min + j + 1];
    rows 0 and ny + 1 pad the outside with walls."""
    hwall: np.ndarray = field(init=False, repr=False)
    """(ny + 1, nx + 2) bool, the same for horizontal walls: hwall[j, i + 1] is on y = y_min + j."""

    def __post_init__(self) -> None:
        free, vwall, hwall = _build_grids(self)
        object.__setattr__(self, "free", free)
        object.__setattr__(self, "vwall", vwall)
        object.__setattr__(self, "hwall", hwall)

    def contains(self, positions: np.ndarray) -> np.ndarray:
        """(...,) bool: the points lie in the union of the (closed) free cells."""
        p = np.asarray(positions, dtype=np.float64)
        u = p - self.bounds[:, 0]
        nx, ny = self.free.shape
        inside = np.zeros(p.shape[:-1], dtype=bool)
        for ex in (-_TOL, _TOL):
            for ey in (-_TOL, _TOL):
                i, j = np.floor(u[..., 0] + ex).astype(np.int64), np.floor(u[..., 1] + ey).astype(np.int64)
                ok = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
                inside |= ok & self.free[np.clip(i, 0, nx - 1), np.clip(j, 0, ny - 1)]
        return inside


def _build_grids(layout: Layout) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    (x0, x1), (y0, y1) = layout.bounds
    nx, ny = round(x1 - x0), round(y1 - y0)
    if not (np.isclose(x1 - x0, nx) and np.isclose(y1 - y0, ny) and np.isclose((x0 - 0.5) % 1, 0)
            and np.isclose((y0 - 0.5) % 1, 0)):
        raise ValueError(f"layout {layout.name!r}: bounds must lie on the half-integer grid, got {layout.bounds}")
    free = np.zeros((nx, ny), dtype=bool)
    ci = layout.cells[:, 0] - round(x0 + 0.5)
    cj = layout.cells[:, 1] - round(y0 + 0.5)
    if (ci < 0).any() or (ci >= nx).any() or (cj < 0).any() or (cj >= ny).any():
        raise ValueError(f"layout {layout.name!r}: a cell lies outside the bounds")
    free[ci, cj] = True
    vwall = np.zeros((nx + 1, ny + 2), dtype=bool)
    hwall = np.zeros((ny + 1, nx + 2), dtype=bool)
    vwall[:, 0] = vwall[:, -1] = True  # outside the bounds counts as wall
    hwall[:, 0] = hwall[:, -1] = True
    for (ax, ay), (bx, by) in layout.walls:
        if np.isclose(ax, bx) and np.isclose(abs(by - ay), 1.0):  # vertical: x = ax, y in [min, min + 1]
            vwall[round(ax - x0), round(min(ay, by) - y0) + 1] = True
        elif np.isclose(ay, by) and np.isclose(abs(bx - ax), 1.0):
            hwall[round(ay - y0), round(min(ax, bx) - x0) + 1] = True
        else:
            raise ValueError(f"layout {layout.name!r}: walls must be axis-aligned unit segments, got "
                             f"{[[ax, ay], [bx, by]]}")
    return free, vwall, hwall


def _load_layouts(path: Path = LAYOUTS_FILE) -> dict[str, Layout]:
    raw = json.loads(path.read_text())
    out = {}
    for name, d in raw.items():
        b = d["bounds"]
        out[name] = Layout(name=name, cells=np.asarray(d["cells"], dtype=np.int64),
                           walls=np.asarray(d["walls"], dtype=np.float64),
                           bounds=np.asarray([b["x"], b["y"]], dtype=np.float64),
                           start=np.asarray(d["start_cell"], dtype=np.float64),
                           action_range=float(d["action_range"]),
                           goal_cells=np.asarray(d["goal_cells"], dtype=np.int64).reshape(-1, 2))
    return out


LAYOUTS: dict[str, Layout] = _load_layouts()


def get_layout(layout: str | Layout) -> Layout:
    """A `Layout` from itself or its name; unknown names raise `ValueError` listing the valid ones."""
    if isinstance(layout, Layout):
        return layout
    if isinstance(layout, str) and layout.lower() in LAYOUTS:
        return LAYOUTS[layout.lower()]
    raise ValueError(f"unknown maze layout {layout!r}; allowed: {', '.join(LAYOUTS)}")


# ---------------------------------------------------------------------------------------------
# Dynamics
# ---------------------------------------------------------------------------------------------
def _first_wall(pa: np.ndarray, pb: np.ndarray, da: np.ndarray, db: np.ndarray, lo_a: float, lo_b: float,
                walls: np.ndarray, free_ab: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Crossings of the grid lines perpendicular to axis a by the moves (pa, pb) -> (pa + da, pb + db).

    Returns (hit, t, line): whether a wall on the line ahead is hit, the fraction of the move at the
    hit (in [0, 1]), and the line's coordinate. `walls[line, row + 1]` and `free_ab[cell_a, cell_b]`
    are the grids in (a, b) order. A point exactly on a wall line that moves away from it is taken to
    be on the free side behind it: it hits the wall only if the cell behind it is free.
    """
    u = pa - lo_a  # lines at the integers 0 .. n_a
    n_a, n_b = free_ab.shape
    forward = da > 0
    line = np.where(forward, np.ceil(u), np.floor(u))  # the nearest line at or ahead of the point
    moving = da != 0
    with np.errstate(over="ignore"):  # a tiny |da| gives t = inf: no crossing
        t = np.divide(line - u, da, out=np.full_like(u, np.inf), where=moving)
    crosses = moving & (t <= 1.0)
    li = np.clip(line.astype(np.int64), 0, n_a)
    on_line = line == u
    if on_line.any():
        # the cells the move leaves (two when the point is also on a line of the other axis: a vertex);
        # outside the bounds is not free
        behind = np.where(forward, li - 1, li)
        ok = (behind >= 0) & (behind < n_a)
        behind = np.clip(behind, 0, n_a - 1)
        behind_free = np.zeros_like(on_line)
        for e in (-_TOL, _TOL):
            row = np.floor(pb - lo_b + e).astype(np.int64)
            valid = ok & (row >= 0) & (row < n_b)
            behind_free |= valid & free_ab[behind, np.clip(row, 0, n_b - 1)]
        crosses &= ~on_line | behind_free
    b_at = pb + np.where(crosses, t, 0.0) * db - lo_b
    r0 = np.clip(np.floor(b_at - _TOL).astype(np.int64), -1, n_b) + 1
    r1 = np.clip(np.floor(b_at + _TOL).astype(np.int64), -1, n_b) + 1
    hit = crosses & (walls[li, r0] | walls[li, r1])
    return hit, t, line + lo_a


def step_batch(layout: str | Layout, positions: np.ndarray, actions: np.ndarray,
               action_range: float | None = None) -> np.ndarray:
    """(N, 2) new positions of N agents at `positions` (N, 2) taking `actions` (N, 2) in [-1, 1].

    Actions are clipped to [-1, 1] and multiplied by `action_range` (default: the layout's). Raises
    `ValueError` for shapes other than (N, 2), non-finite values, or positions outside the free cells.
    """
    lay = get_layout(layout)
    p = np.array(positions, dtype=np.float64)  # a copy: the input is never modified
    a = np.asarray(actions, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or a.shape != p.shape:
        raise ValueError(f"positions and actions must both have shape (N, 2), got {p.shape} and {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError("actions must be finite (no NaN or inf); allowed range [-1, 1], larger values are clipped")
    if not np.isfinite(p).all() or not lay.contains(p).all():
        raise ValueError(f"positions must lie inside the free cells of {lay.name!r}")
    scale = lay.action_range if action_range is None else float(action_range)
    if not 0 < scale < 1:
        raise ValueError(f"action_range must be in (0, 1) so that one step crosses at most one grid line, got {scale}")
    d = np.clip(a, -1.0, 1.0) * scale
    (x0, _), (y0, _) = lay.bounds
    free_t = lay.free.T
    for _ in range(MAX_HITS):
        hx, tx, cx = _first_wall(p[:, 0], p[:, 1], d[:, 0], d[:, 1], x0, y0, lay.vwall, lay.free)
        hy, ty, cy = _first_wall(p[:, 1], p[:, 0], d[:, 1], d[:, 0], y0, x0, lay.hwall, free_t)
        use_x = hx & (~hy | (tx <= ty))
        use_y = hy & ~use_x
        t = np.where(use_x, tx, np.where(use_y, ty, 1.0))
        p += t[:, None] * d
        # stop PULLBACK before the wall, keep the motion parallel to it for the next round
        p[use_x, 0] = cx[use_x] - np.sign(d[use_x, 0]) * PULLBACK
        p[use_y, 1] = cy[use_y] - np.sign(d[use_y, 1]) * PULLBACK
        rest = 1.0 - t
        d = np.stack([np.where(use_y, rest * d[:, 0], 0.0), np.where(use_x, rest * d[:, 1], 0.0)], axis=1)
        if not (use_x | use_y).any():
            break
    return p


# ---------------------------------------------------------------------------------------------
# The gymnasium environment
# ---------------------------------------------------------------------------------------------
class MazeEnv(gym.Env):
    """A point agent in a 2D maze. Observation (x, y) float32; action in [-1, 1]^2 (clipped), scaled
    by the action range; reward 0; truncated after `max_episode_steps`, never terminated."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, layout: str = "square_a", max_episode_steps: int = 50, action_range: float | None = None,
                 random_start: bool = False, render_mode: str | None = None):
        self.layout = get_layout(layout)
        if max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be >= 1, got {max_episode_steps}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.max_episode_steps = int(max_episode_steps)
        self.action_range = self.layout.action_range if action_range is None else float(action_range)
        if not 0 < self.action_range < 1:
            raise ValueError(f"action_range must be in (0, 1), got {self.action_range}")
        self.random_start = random_start
        self.render_mode = render_mode
        lo, hi = self.layout.bounds[:, 0], self.layout.bounds[:, 1]
        self.observation_space = gym.spaces.Box(lo.astype(np.float32), hi.astype(np.float32), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._pos = self.layout.start.copy()
        self._steps = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._pos = self.layout.start.copy()
        if self.random_start:  # uniform in the start cell, 0.05 away from its sides
            self._pos = self._pos + self.np_random.uniform(-0.45, 0.45, size=2)
        self._steps = 0
        return self._pos.astype(np.float32), {}

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,):
            raise ValueError(f"action must have shape (2,), got {a.shape}")
        self._pos = step_batch(self.layout, self._pos[None], a[None], self.action_range)[0]
        self._steps += 1
        truncated = self._steps >= self.max_episode_steps
        return self._pos.astype(np.float32), 0.0, False, truncated, {}

    def rng_state(self) -> dict:
        """The state of the env's random stream (for exact resumption of a run)."""
        return self.np_random.bit_generator.state

    def set_rng_state(self, state: dict) -> None:
        self.np_random.bit_generator.state = state

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return render_rgb(self.layout, self._pos)


def render_rgb(layout: str | Layout, position: np.ndarray | None = None, pixels_per_unit: int = 32) -> np.ndarray:
    """(H, W, 3) uint8 picture of the maze: white free cells, grey outside, black walls, red agent."""
    lay = get_layout(layout)
    (x0, x1), (y0, y1) = lay.bounds
    ppu = pixels_per_unit
    w, h = round((x1 - x0) * ppu), round((y1 - y0) * ppu)
    img = np.full((h, w, 3), 200, dtype=np.uint8)
    for cx, cy in lay.cells:
        c0, r0 = round((cx - 0.5 - x0) * ppu), round((y1 - cy - 0.5) * ppu)
        img[r0:r0 + ppu, c0:c0 + ppu] = 255
    lw = max(1, ppu // 16)
    for (ax, ay), (bx, by) in lay.walls:
        c0, c1 = sorted((round((ax - x0) * ppu), round((bx - x0) * ppu)))
        r0, r1 = sorted((round((y1 - ay) * ppu), round((y1 - by) * ppu)))
        img[max(r0 - lw, 0):r1 + lw, max(c0 - lw, 0):c1 + lw] = 0
    if position is not None:
        yy, xx = np.mgrid[0:h, 0:w]
        px, py = (position[0] - x0) * ppu, (y1 - position[1]) * ppu
        img[(xx - px) ** 2 + (yy - py) ** 2 <= (ppu / 6) ** 2] = (220, 30, 30)
    return img


for _name in LAYOUTS:
    if f"Maze-{_name}-v0" not in gym.registry:
        gym.register(id=f"Maze-{_name}-v0", entry_point="maze_env:MazeEnv", kwargs={"layout": _name})


# ---------------------------------------------------------------------------------------------
# Metrics
# ---------------------------------------------------------------------------------------------
def coverage(positions: np.ndarray, layout: str | Layout, bin_size: float = 0.5) -> float:
    """Fraction of the free-space bins (square bins of side `bin_size` over the bounds, counted where
    the bin centre lies in a free cell) that contain at least one of `positions` (..., 2)."""
    lay = get_layout(layout)
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    if not bin_size > 0:
        raise ValueError(f"bin_size must be positive, got {bin_size}")
    if p.shape[0] == 0 or not np.isfinite(p).all():
        raise ValueError("coverage needs a non-empty array of finite positions of shape (..., 2)")
    lo, hi = lay.bounds[:, 0], lay.bounds[:, 1]
    nbins = np.ceil((hi - lo) / bin_size - 1e-9).astype(np.int64)
    gx, gy = np.meshgrid(lo[0] + (np.arange(nbins[0]) + 0.5) * bin_size,
                         lo[1] + (np.arange(nbins[1]) + 0.5) * bin_size, indexing="ij")
    is_free = lay.contains(np.stack([gx, gy], -1))  # (nbx, nby)
    idx = np.clip(np.floor((p - lo) / bin_size).astype(np.int64), 0, nbins - 1)
    visited = np.zeros_like(is_free)
    visited[idx[:, 0], idx[:, 1]] = True
    return float((visited & is_free).sum() / is_free.sum())


def skill_discriminability(trajectories: np.ndarray, skills: np.ndarray | None = None, test_fraction: float = 0.5,
                           seed: int = 0, classifier: str = "knn") -> dict[str, float]:
    """Held-out accuracy of a fresh classifier that predicts the skill index from (a) the final state
    and (b) the whole trajectory.

    `trajectories` (K, M, T+1, 2): M sampled trajectories of each of K skills (the label is the index
    k; `skills` is accepted for symmetry with the trajectory files and only checked for length). A
    seeded `test_fraction` of the trajectory indices 0..M-1 is held out, the same for every skill. `classifier`: "knn"
    (1-nearest neighbour) or "logistic" (multinomial logistic regression on standardised inputs).
    Returns {"final_state_accuracy", "trajectory_accuracy", "chance"} with chance = 1/K.
    """
    from sklearn.linear_model import LogisticRegression
    from sklearn.neighbors import KNeighborsClassifier
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    tr = np.asarray(trajectories, dtype=np.float64)
    if tr.ndim != 4 or tr.shape[-1] != 2 or tr.shape[0] < 2 or tr.shape[1] < 2:
        raise ValueError(f"trajectories must have shape (K >= 2, M >= 2, T+1, 2), got {tr.shape}")
    if skills is not None and len(skills) != tr.shape[0]:
        raise ValueError(f"skills has {len(skills)} entries for {tr.shape[0]} skills of trajectories")
    if not 0 < test_fraction < 1:
        raise ValueError(f"test_fraction must be in (0, 1), got {test_fraction}")
    if classifier not in ("knn", "logistic"):
        raise ValueError(f"classifier must be 'knn' or 'logistic', got {classifier!r}")
    K, M = tr.shape[:2]
    n_test = min(max(1, round(M * test_fraction)), M - 1)
    rng = np.random.default_rng(seed)
    test_mask = np.zeros((K, M), dtype=bool)  # the same held-out trajectory indices for every skill
    test_mask[:, rng.permutation(M)[:n_test]] = True
    labels = np.repeat(np.arange(K), M).reshape(K, M)

    def fit_score(features: np.ndarray) -> float:
        x = features.reshape(K, M, -1)
        if classifier == "knn":
            model = KNeighborsClassifier(n_neighbors=1)
        else:
            model = make_pipeline(StandardScaler(), LogisticRegression(max_iter=2000))
        model.fit(x[~test_mask], labels[~test_mask])
        return float(model.score(x[test_mask], labels[test_mask]))

    return {"final_state_accuracy": fit_score(tr[:, :, -1]), "trajectory_accuracy": fit_score(tr),
            "chance": 1.0 / K}


# ---------------------------------------------------------------------------------------------
# Trajectory files and figures
# ---------------------------------------------------------------------------------------------
def save_trajectories(path: str | Path, positions: np.ndarray, skills: np.ndarray,
                      positions_det: np.ndarray | None = None, **meta: Any) -> None:
    """Write the trajectory file every maze run ends with (`.npz`):

    - `positions` (K, M, T+1, 2) float32: M trajectories per skill, sampled with the training
      exploration noise, from the start position (index 0) to the final state (index T);
    - `skills` (K, ...) float32: the skill vector of each row (one-hot for discrete skills);
    - `positions_det` (K, 1, T+1, 2) float32, optional: the deterministic rollout of each skill;
    - `meta`: a JSON string of the keyword arguments (layout, method, seed, ...).
    Written to a temporary file, then renamed, so a crash never leaves a half-written file.
    """
    positions = np.asarray(positions, dtype=np.float32)
    skills = np.asarray(skills, dtype=np.float32)
    if positions.ndim != 4 or positions.shape[-1] != 2 or len(skills) != positions.shape[0]:
        raise ValueError(f"positions must be (K, M, T+1, 2) with one skill row per K, got {positions.shape} "
                         f"and skills {skills.shape}")
    arrays = {"positions": positions, "skills": skills, "meta": np.asarray(json.dumps(meta))}
    if positions_det is not None:
        arrays["positions_det"] = np.asarray(positions_det, dtype=np.float32)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(path)


def load_trajectories(path: str | Path) -> dict[str, Any]:
    """Read a file written by `save_trajectories`; `meta` comes back as a dict. Missing or malformed
    files raise `FileNotFoundError` / `ValueError`."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no trajectory file at {path}")
    try:
        with np.load(path, allow_pickle=False) as f:
            data = {k: f[k] for k in f.files}
    except Exception as e:  # zip or format errors from numpy
        raise ValueError(f"{path} is not a readable trajectory .npz file: {e}") from e
    missing = [k for k in TRAJECTORY_KEYS if k not in data]
    if missing:
        raise ValueError(f"{path} lacks {missing}; a trajectory file holds {list(TRAJECTORY_KEYS)} (+ positions_det)")
    data["meta"] = json.loads(str(data["meta"])) if "meta" in data else {}
    return data


def plot_trajectories(trajectories: np.ndarray, skills: np.ndarray | None, layout: str | Layout,
                      path: str | Path | None = None, title: str | None = None, ax=None):
    """The paper's figure: walls in black, one colour per skill (tab10 up to 10 skills, tab20 up to 20,
    else a continuous map), trajectories at alpha 0.3 and width 2, a black dot at the start, axes off,
    limits = bounds +- 0.05. `trajectories` (K, M, T+1, 2). Saves a PNG to `path` when given; returns
    the matplotlib figure."""
    import matplotlib

    if ax is None and path is not None:
        matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    lay = get_layout(layout)
    tr = np.asarray(trajectories)
    if tr.ndim != 4 or tr.shape[-1] != 2:
        raise ValueError(f"trajectories must have shape (K, M, T+1, 2), got {tr.shape}")
    K = tr.shape[0]
    cmap = plt.get_cmap("tab10" if K <= 10 else "tab20" if K <= 20 else "hsv")
    colours = [cmap(k) if K <= 20 else cmap(k / K) for k in range(K)]
    own = ax is None
    if own:
        fig, ax = plt.subplots(figsize=(4, 4 * (lay.bounds[1, 1] - lay.bounds[1, 0]) /
                                        (lay.bounds[0, 1] - lay.bounds[0, 0]) + 0.3))
    fig = ax.figure
    for (ax_, ay_), (bx_, by_) in lay.walls:
        ax.plot([ax_, bx_], [ay_, by_], color="black", linewidth=2, solid_capstyle="round")
    for k in range(K):
        for m in range(tr.shape[1]):
            ax.plot(tr[k, m, :, 0], tr[k, m, :, 1], color=colours[k], alpha=0.3, linewidth=2)
    ax.plot(*tr[0, 0, 0], "o", color="black", markersize=6)
    ax.set_xlim(lay.bounds[0, 0] - 0.05, lay.bounds[0, 1] + 0.05)
    ax.set_ylim(lay.bounds[1, 0] - 0.05, lay.bounds[1, 1] + 0.05)
    ax.set_aspect("equal")
    ax.axis("off")
    if title:
        ax.set_title(title)
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=120, bbox_inches="tight")
    if own and path is not None:
        plt.close(fig)
    return fig


def random_walk(layout: str | Layout, num_agents: int, steps: int, seed: int = 0,
                action_range: float | None = None) -> np.ndarray:
    """(num_agents, steps + 1, 2) trajectories of uniform random actions from the start position."""
    lay = get_layout(layout)
    rng = np.random.default_rng(seed)
    out = np.empty((num_agents, steps + 1, 2))
    out[:, 0] = lay.start
    for t in range(steps):
        out[:, t + 1] = step_batch(lay, out[:, t], rng.uniform(-1, 1, size=(num_agents, 2)), action_range)
    return out
