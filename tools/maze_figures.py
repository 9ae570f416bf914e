"""The maze study's figures: the paper's Figs. 2-4 and 8 drawn from the runs' sampled trajectories, each group
at its median seed (figure_<name>.png) and with every seed (figure_<name>_seeds.png). tools/maze_report.py
calls `study_figures`."""

from __future__ import annotations

import math
from pathlib import Path

import maze_env
from tools.maze_study import DEFAULT_LAMBDA, LAMBDAS, LARGE_LAMBDA, MAZES, NAMES, SCRIPTS, SKILLS30, replace_atomically

CAPTION = ("Each colour is one skill: 20 trajectories of 50 steps sampled from it with exploration noise on. "
           "Black dot: the start; black lines: walls.")


def median_seed(metrics: dict[int, dict]) -> int:
    """The seed whose all-state coverage (bin 0.5) is the median of its group: the shown seed is chosen by a
    rule, not by eye (the lower middle one for an even count; equal coverages in seed order)."""
    order = sorted(metrics, key=lambda s: (metrics[s]["coverage_all_0.5"], s))
    return order[(len(order) - 1) // 2]


def figure(panels: list[tuple[str | None, str, dict | None]], ncols: int, path: Path, caption: str) -> None:
    """One panel per (title, maze, trajectory data or None for a run not done), the paper's style, with the
    caption under the panels."""
    import textwrap

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    nrows = math.ceil(len(panels) / ncols)

    def aspect(maze: str) -> float:  # height / width of a maze's bounds; 1 for an empty place
        if not maze:
            return 1.0
        (x0, x1), (y0, y1) = maze_env.get_layout(maze).bounds
        return (y1 - y0) / (x1 - x0)

    # each row as tall as its tallest maze needs (a wide maze's row is lower), plus room for the titles
    heights = [max(aspect(maze) for _, maze, _ in panels[r * ncols:(r + 1) * ncols]) * 3.0 + 0.5 for r in range(nrows)]
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.0 * ncols, sum(heights)), squeeze=False, layout="constrained",
                             gridspec_kw={"height_ratios": heights})
    for ax, (title, maze, data) in zip(axes.flat, panels, strict=False):
        if data is None:  # a run not done; no title: an empty place in the grid
            ax.set_axis_off()
            ax.set_title(f"{title}\n(not run)" if title else "", fontsize=9)
            continue
        maze_env.plot_trajectories(data["positions"], data["skills"], maze, ax=ax)
        ax.set_title(title, fontsize=9)
    for ax in list(axes.flat)[len(panels):]:
        ax.set_axis_off()
    fig.text(0.01, 0, textwrap.fill(caption, width=int(32 * ncols)), fontsize=8, va="top", ha="left")
    replace_atomically(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png", bbox_inches="tight"))
    plt.close(fig)



def figure_groups(runs: dict) -> dict[str, tuple[list[tuple[str, str, str]], int, str]]:
    """{figure name: (panels as (title, maze, method), columns, what the figure shows)}: the paper's Figs. 2-4
    and 8, and the large-lambda investigation where any of its runs is in `runs`."""
    groups = {
        "methods": ([(f"{NAMES[m]}, {maze}", maze, m) for maze in MAZES for m in SCRIPTS], len(SCRIPTS),
                    "HUSD, CIC, MOSS, BeCL and APT on both mazes, 10 skills (the paper's Figs. 2-3; APT has no "
                    "skills: its colours are 10 groups of 20 rollouts of its one policy)."),
        "30skills": ([(f"{NAMES[m]}, 30 skills", "square_tree", f"{m}_30skills") for m in SKILLS30], len(SKILLS30),
                     "30 skills on square_tree (the paper's Fig. 4)."),
        "lambda": ([(f"lambda = {lam:g}" + (" (default)" if lam == DEFAULT_LAMBDA else ""), "square_a",
                     "husd" if lam == DEFAULT_LAMBDA else f"husd_lambda{lam}") for lam in sorted({*LAMBDAS,
                                                                                                 DEFAULT_LAMBDA})],
                   4, "HUSD's lambda on square_a (the paper's Fig. 8 and the default, 15)."),
    }
    if any(("square_a", method) in runs for method, _, _ in LARGE_LAMBDA):
        groups["large_lambda"] = ([(f"lambda = {lam:g}", "square_a", f"husd_lambda{lam}") for lam in (10000, 100000)]
                                  + [(label.replace(", ", "\n", 1), "square_a", method)
                                     for method, _, label in LARGE_LAMBDA], 4,
                                  "Large lambdas and the probes of why they collapse, on square_a.")
    return groups


def median_figure(name: str, panels: list, ncols: int, what: str, runs: dict, metrics: dict[str, dict[int, dict]],
                  out: Path) -> dict:
    """figure_<name>.png: each panel at its run group's median seed, named in its title. Returns
    {"caption", "shown": {panel: seed}}."""
    shown, median_panels = {}, []
    for title, maze, method in panels:
        per_seed = runs.get((maze, method), {})
        if not per_seed:
            median_panels.append((title, maze, None))
            continue
        seed = median_seed(metrics[f"{maze}/{method}"])
        shown[f"{maze}/{method}"] = seed
        n = len(per_seed)
        note = f"seed {seed}" + (", the only seed" if n == 1 else f", median of {n}" if n % 2 else
                                 f", lower coverage of the middle 2 of {n}" if n > 2 else ", lower coverage of 2")
        median_panels.append((f"{title}\n{note}", maze, per_seed[seed]))
    caption = (f"{what} {CAPTION} Each panel shows the median seed of its runs by all-state coverage (bin 0.5), "
               "named in its title (of an even number of seeds, the lower-coverage one of the middle two: with 2 "
               f"seeds, the seed of lower coverage); figure_{name}_seeds.png shows every seed.")
    figure(median_panels, ncols, out / f"figure_{name}.png", caption)
    return {"caption": caption, "shown": shown}


def seeds_figure(name: str, panels: list, ncols: int, what: str, runs: dict, out: Path) -> None:
    """figure_<name>_seeds.png: each row of the median figure becomes one row per seed (none without runs)."""
    seeds = sorted({s for _, maze, method in panels for s in runs.get((maze, method), {})})
    seed_panels = []
    for row in range(0, len(panels), ncols):
        for s in seeds:
            chunk = [(f"{title}\nseed {s}", maze, runs.get((maze, method), {}).get(s))
                     for title, maze, method in panels[row:row + ncols]]
            seed_panels += chunk + [(None, "", None)] * (ncols - len(chunk))
    if seeds:
        figure(seed_panels, ncols, out / f"figure_{name}_seeds.png",
               f"{what} {CAPTION} One row per seed; 'not run': that seed of the run is not done.")


def study_figures(runs: dict, metrics: dict[str, dict[int, dict]], out: Path) -> dict[str, dict]:
    """The paper's Figs. 2-4 and 8 at each group's median seed (figure_<name>.png) and with every seed
    (figure_<name>_seeds.png, one row per seed). Returns {figure: {"caption", "shown": {panel: seed}}}."""
    shown_all = {}
    for name, (panels, ncols, what) in figure_groups(runs).items():
        shown_all[name] = median_figure(name, panels, ncols, what, runs, metrics, out)
        seeds_figure(name, panels, ncols, what, runs, out)
    return shown_all
