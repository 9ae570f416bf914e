"""What one short run computes under the numerical settings it is started with.

A from-scratch control run on walker_stand (seed 0, width and batch 256, 4,500 frames: 251 updates after
the 4,000 seed frames, one evaluation episode every 1,500 frames), the first 4,500 frames of the reference
run `walker_stand_ddpg_seed0/` on the settings it is started with. Then one JSON line on stdout (the run's
own output goes to stderr): the evaluations, a hash of the networks at initialisation and of every network's
and optimiser's final state, the environment variables that choose the libraries' code paths, the threads,
torch's CPU capability, this CPU, and the costs (the median CPU milliseconds of one update, the run's CPU and
wall seconds). Two lines with the same `weights` computed the same bits. Started under different variables
it shows which of them change the float results on this machine:

    MKL_CBWR=COMPATIBLE python results/repro/fingerprint.py --name mkl_cbwr >> results/repro/fingerprints.jsonl
    python results/repro/fingerprint.py --table     # fingerprints.jsonl as results/repro/README.md's tables

results/repro/README.md lists the command of every line of fingerprints.jsonl.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
LINES = HERE / "fingerprints.jsonl"
PREFIXES = ("MKL_", "ATEN_", "ONEDNN_", "DNNL_", "NPY_", "GLIBC_", "OMP_", "OPENBLAS_")
"""the environment variables recorded: the ones that choose a library's code path or its threads"""


def weights_hash(states) -> str:
    """sha256 of every tensor's bytes (and every other value's repr) in a nested state, keys in sorted order."""
    import torch

    h = hashlib.sha256()

    def feed(x):
        if isinstance(x, torch.Tensor):
            h.update(x.detach().cpu().contiguous().numpy().tobytes())
        elif isinstance(x, dict):
            for k in sorted(x, key=str):
                feed(x[k])
        elif isinstance(x, list | tuple):
            for v in x:
                feed(v)
        else:
            h.update(repr(x).encode())

    feed(states)
    return h.hexdigest()[:16]


def run(a: argparse.Namespace) -> dict:
    sys.path[:0] = [str(ROOT), str(ROOT / "tests")]
    import torch
    from test_repro import cpu

    import husd_ddpg

    agents, update_s, init, update = [], [], husd_ddpg.Agent.__init__, husd_ddpg.Agent.update

    def keep(self, *args, **kw):  # the agent, and its networks' hash before any update
        init(self, *args, **kw)
        agents.append((self, weights_hash({k: m.state_dict() for k, m in sorted(self.modules().items())})))

    def timed(self, *args, **kw):  # CPU time of each update (all of the process's threads)
        t = time.process_time()
        out = update(self, *args, **kw)
        update_s.append(time.process_time() - t)
        return out

    husd_ddpg.Agent.__init__, husd_ddpg.Agent.update = keep, timed
    torch.backends.mkldnn.enabled = not a.no_mkldnn
    if a.deterministic:
        torch.use_deterministic_algorithms(True)
    with tempfile.TemporaryDirectory() as d, contextlib.redirect_stdout(sys.stderr):
        args = husd_ddpg.Args(mode="finetune", env_id="walker_stand", from_scratch=True, seed=0, hidden_dim=256,
                              batch_size=256, num_train_frames=a.frames, eval_every_frames=1500,
                              num_eval_episodes=1, threads=a.threads, cuda=False, progress=False, run_dir=d)
        wall, cpu_s = time.time(), time.process_time()
        husd_ddpg.main(args)
        wall, cpu_s = time.time() - wall, time.process_time() - cpu_s
        evals = (Path(d) / "eval.csv").read_text().splitlines()[1:]
        commit = json.loads((Path(d) / "config.json").read_text())["git_commit"]
    agent, init_hash = agents[0]
    c = cpu()
    return {"name": a.name, "env": {k: v for k, v in sorted(os.environ.items()) if k.startswith(PREFIXES)},
            "threads": a.threads, "mkldnn": not a.no_mkldnn, "deterministic": a.deterministic, "frames": a.frames,
            "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(), "eval": evals, "init": init_hash,
            "weights": weights_hash({k: m.state_dict() for k, m in sorted(agent.modules().items())}),
            "updates": len(update_s), "update_ms": round(1e3 * statistics.median(update_s), 2),
            "cpu_s": round(cpu_s, 1), "wall_s": round(wall, 1), "git_commit": commit,
            "cpu": f"{c['model_name']} ({c['vendor_id']}, family/model/stepping {'/'.join(c['family_model_stepping'])};"
                   f" {' '.join(c['isa'])})", "libc": c["libc"], "torch": torch.__version__}


def table(lines: list[dict]) -> str:
    """README.md's tables: one row per line, then the median costs of each setting run more than once beside
    the default's."""
    def setting(r):
        extra = [f"--threads {r['threads']}"] * (r["threads"] != 1) + ["--deterministic"] * r["deterministic"] + \
                ["--no-mkldnn"] * (not r["mkldnn"])
        return " ".join([f"`{k}={v}`" for k, v in r["env"].items()] + [f"`{e}`" for e in extra]) or "(none)"

    out = ["| line | setting | evaluations at 1,500, 3,000, 4,500 | init | weights | the same bits as lines | "
           "update, CPU ms |", "|---|---|---|---|---|---|---|"]
    for i, r in enumerate(lines, 1):
        evals = ", ".join(e.split(",")[1] for e in r["eval"])
        same = ", ".join(str(j) for j, q in enumerate(lines, 1) if q["weights"] == r["weights"] and j != i)
        out.append(f"| {i} `{r['name']}` | {setting(r)} | {evals} | `{r['init'][:8]}` | `{r['weights'][:8]}` | "
                   f"{same or 'none'} | {r['update_ms']} |")
    runs = {}
    for r in lines:
        runs.setdefault(r["name"], []).append(r)
    med = {n: [statistics.median(r[k] for r in v) for k in ("update_ms", "cpu_s")] for n, v in runs.items()}
    out += ["", "| setting | runs | update, CPU ms (median) | beside `default` | whole run, CPU s (median) | beside "
            "`default` |", "|---|---|---|---|---|---|"]
    out += [f"| `{n}` | {len(runs[n])} | {u:.2f} | {u / med['default'][0]:.2f}x | {c:.1f} | "
            f"{c / med['default'][1]:.2f}x |" for n, (u, c) in med.items() if len(runs[n]) > 1]
    return "\n".join(out)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--name", help="the setting's name in the table")
    p.add_argument("--frames", type=int, default=4500, help="frames (updates start at 4,000)")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    p.add_argument("--deterministic", action="store_true", help="torch.use_deterministic_algorithms(True)")
    p.add_argument("--no-mkldnn", action="store_true", help="torch.backends.mkldnn.enabled = False")
    p.add_argument("--table", action="store_true", help="print fingerprints.jsonl as a Markdown table instead")
    a = p.parse_args()
    if a.table:
        print(table([json.loads(ln) for ln in LINES.read_text().splitlines()]))
    elif a.name:
        print(json.dumps(run(a)))
    else:
        p.error("give --name (one run) or --table")


if __name__ == "__main__":
    main()
