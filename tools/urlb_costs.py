"""What the runs of a URLB study cost: `OUT/runs.md` and `OUT/runs.json`, which `python -m tools.urlb_report` writes
beside its report (`write_costs`).

Every finished run (a `done.json`) under the report's --runs folders, pretraining and finetuning, including the
runs the report leaves out: where it is, its method (tools/urlb_names.py), the commit that trained it (config.json
`git_commit`), its wall-clock minutes (done.json `time_s`: evaluations included, the processes of a resumed run
summed) and its CPU (config.json `cpu_info`, else `cpu`, else NO_CPU; a resume on another CPU adds its own); and the
totals per stage, domain and method. A folder that is not a URLB run (a maze run, say) is not listed.
"""

from __future__ import annotations

import json
from pathlib import Path

import urlb_env
from tools import urlb_mmd
from tools.urlb_names import DISPLAY_NAMES, PAPER_ESTIMATOR, by_name, is_husd, setting_name

NO_CPU = "not recorded"
"""a run's CPU where its config.json names none (runs made before the scripts recorded it)"""
RUNS_LINK = "Every finished run under --runs, with the commit that trained it and its minutes: [runs.md](runs.md)."
"""the line of report.md that points to runs.md"""
TABLE_HEAD = ["| stage | domain | method | runs | tasks | seeds | minutes per run | hours in all | commits | CPU |",
              "|---|---|---|---|---|---|---|---|---|---|"]
"""runs.md's table of the groups"""


# ---------------------------------------------------------------------------------------------
# The CPU of a run
# ---------------------------------------------------------------------------------------------
def cpu_kind(cpu: str | None, info: dict | None) -> str:
    """A CPU as the runs tables name it: from config.json's `cpu_info` (model name, vendor, family, model,
    stepping), else its `cpu` model name, else NO_CPU."""
    if info and info.get("vendor"):
        return (f"{info.get('model_name') or cpu or info['vendor']} ({info['vendor']} "
                f"{info.get('family')}/{info.get('model')}/{info.get('stepping')})")
    if info and info.get("processor"):  # a run off Linux: what platform gave
        return str(info["processor"])
    return cpu or NO_CPU


def run_cpus(cfg: dict) -> list[str]:
    """The CPUs of a run's processes, the one that began it first, then each resume's that differs."""
    kinds = [cpu_kind(cfg.get("cpu"), cfg.get("cpu_info"))]
    for r in cfg.get("resumed_at") or []:
        if "cpu" in r or "cpu_info" in r:  # older resumes recorded no CPU: nothing to add
            kind = cpu_kind(r.get("cpu"), r.get("cpu_info"))
            if kind not in kinds:
                kinds.append(kind)
    return kinds


# ---------------------------------------------------------------------------------------------
# The runs and their groups
# ---------------------------------------------------------------------------------------------
def run_cost(run: Path, base: Path) -> dict | None:
    """One finished run's row of runs.json (named relative to `base`), or None when it is not a URLB run."""
    try:
        cfg = json.loads((run / "config.json").read_text())
        fin = json.loads((run / "done.json").read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{run}: unreadable config.json or done.json ({e})") from e
    env_id = str(cfg.get("env_id", "")).lower()
    if env_id not in urlb_env.TASKS and env_id not in urlb_env.DOMAINS:
        return None  # not a URLB run (a maze run, say)
    missing = [k for k in ("exp_name", "seed", "mode") if k not in cfg]
    if missing or "time_s" not in fin:
        raise ValueError(f"{run}: config.json lacks {missing} or done.json lacks time_s")
    name = str(cfg["exp_name"])
    shown = (setting_name(float(cfg["mmd_lambda"]), str(cfg.get("mmd_estimator", PAPER_ESTIMATOR)))
             if is_husd(name) and "mmd_lambda" in cfg else DISPLAY_NAMES.get(name, name))
    return {"run": str(run.relative_to(base)), "stage": str(cfg["mode"]), "exp_name": name,
            "method": shown, "env_id": env_id, "domain": urlb_env.domain_of(env_id),
            "seed": int(cfg["seed"]), "frames": fin.get("frames"),
            "minutes": round(float(fin["time_s"]) / 60, 1),
            "commit": str(cfg.get("git_commit") or "")[:7], "cpu": cfg.get("cpu"),
            "cpus": run_cpus(cfg)}


def run_costs(roots: list[Path]) -> list[dict]:
    """Every finished run (done.json) under roots, pretraining and finetuning, whether or not the report uses it
    (run_cost); a run is named from urlb_mmd.name_base."""
    rows = []
    for root in roots:
        base = urlb_mmd.name_base(root, roots)
        rows += [r for done in sorted(root.rglob("done.json")) if (r := run_cost(done.parent, base)) is not None]
    return rows


def cost_groups(rows: list[dict]) -> list[dict]:
    """The runs grouped by stage, domain and method (pretraining first, methods in by_name order): how many, the
    range of their minutes, their hours in all, their commits and CPUs."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["stage"], r["domain"], r["exp_name"]), []).append(r)
    order = {m: i for i, m in enumerate(by_name({k[2] for k in groups}))}
    out = []
    for (stage, domain, name), rs in sorted(groups.items(), key=lambda kv: (kv[0][0] != "pretrain",
                                            list(urlb_env.DOMAINS).index(kv[0][1]), order[kv[0][2]])):
        mins = [r["minutes"] for r in rs]
        out.append({"stage": stage, "domain": domain, "exp_name": name, "method": rs[0]["method"], "runs": len(rs),
                    "tasks": sorted({r["env_id"] for r in rs}), "seeds": sorted({r["seed"] for r in rs}),
                    "minutes_min": min(mins), "minutes_max": max(mins), "hours": round(sum(mins) / 60, 2),
                    "commits": sorted({r["commit"] for r in rs}),
                    "cpus": sorted({c for r in rs for c in r["cpus"]}, key=lambda c: (c == NO_CPU, c))})
    return out


# ---------------------------------------------------------------------------------------------
# runs.md and runs.json
# ---------------------------------------------------------------------------------------------
def minutes_range(g: dict) -> str:
    lo, hi = f"{g['minutes_min']:.0f}", f"{g['minutes_max']:.0f}"
    return lo if lo == hi else f"{lo}-{hi}"


def costs_lines(res: dict) -> list[str]:
    """runs.md's lines of write_costs's result."""
    rows, groups, hours = res["runs"], res["groups"], res["hours"]
    lines = ["# Runs and their cost", "", f"Generated by `{res['command']}`: every finished run (a `done.json`) under "
             "--runs, pretraining and finetuning, including the runs the report leaves out. Minutes: `done.json` "
             "`time_s` (wall clock, evaluations included, the processes of a resumed run summed); commit: "
             "`config.json` `git_commit`; CPU: `config.json` `cpu_info` (model name, vendor, family/model/stepping), "
             f"or its `cpu` model name where it has no `cpu_info`, or \"{NO_CPU}\" (runs made before either was "
             "recorded); a resume on another CPU adds it.", "", *TABLE_HEAD]
    for g in groups:
        tasks = "-" if g["stage"] == "pretrain" else ", ".join(g["tasks"])
        lines.append(f"| {g['stage']} | {g['domain']} | {g['method']} | {g['runs']} | {tasks} | "
                     f"{', '.join(map(str, g['seeds']))} | {minutes_range(g)} | "
                     f"{g['hours']:.1f} | {', '.join(g['commits'])} | {'; '.join(g['cpus'])} |")
    lines += ["", f"In all: {len(rows)} runs, {hours:.1f} hours of run time.", "", "## Every run", "",
              "| run | method | commit | minutes | CPU |", "|---|---|---|---|---|"]
    return lines + [f"| {r['run']} | {r['method']} | {r['commit']} | {r['minutes']:.0f} | {' then '.join(r['cpus'])} |"
                    for r in rows] + [""]


def write_costs(roots: list[Path], out: Path, cmd: str) -> dict:
    """OUT/runs.md and OUT/runs.json: every finished run under --runs with its commit, minutes and CPU, and the
    totals per stage, domain and method."""
    rows = run_costs(roots)
    hours = round(sum(r["minutes"] for r in rows) / 60, 2)
    res = {"command": cmd, "runs": rows, "groups": cost_groups(rows), "hours": hours}
    out.mkdir(parents=True, exist_ok=True)
    (out / "runs.json").write_text(json.dumps(res, indent=2, ensure_ascii=False) + "\n")
    (out / "runs.md").write_text("\n".join(costs_lines(res)))
    return res
