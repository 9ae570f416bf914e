"""The five algorithm scripts are copies on purpose: the blocks every script shares are the same text in all of
them, `diff cic_ddpg.py <script>` stays small, `main` fits on two screens, and each script's reader's map points
at what exists (the lines of mmd.py it cites included)."""

import ast
import difflib
import functools
import re
from pathlib import Path

import pytest
from conftest import SCRIPTS

import mmd

ROOT = Path(__file__).resolve().parent.parent
SHARED = [
    # the DDPG core, replay, the loop and evaluation
    "weight_init", "mlp", "Actor", "Critic", "explore", "Agent.act", "Agent.update_critic", "Agent.update_actor",
    "Agent.update", "ReplayBuffer", "to_torch", "main", "choose_skill", "finish_run", "evaluate_and_log", "evaluate",
    # the plumbing
    "resolve", "check_positive", "check_range", "check_schedule", "replay_capacity", "make_env", "finished_run",
    "open_run_dir", "refuse_other_flags", "seed_everything", "LoopState", "checkpoint_if_due", "save_checkpoint",
    "restore_checkpoint", "save_snapshot", "load_snapshot", "load_pretrained", "atomic_save", "atomic_write_json",
    "RunLog", "write_config", "cpu_model", "cpu_info", "git_commit", "<main guard>", "SNAPSHOT_FORMAT",
    "RUN_CONTROL_FLAGS", "SETTING_FLAGS", "LOG_EVERY", "by_setting",
]
"""top-level names (and Agent's methods) whose source must be identical in every script"""
DIFF_BOUND = {"husd_ddpg": 117, "apt_ddpg": 185, "becl_ddpg": 190, "moss_ddpg": 170}
"""the most lines `diff cic_ddpg.py <script>` may add and remove: HUSD's MMD term (its two estimators, lambda per
domain), APT's ICM and missing skills, BeCL's one-hot skills and contrastive steps, MOSS's half skills and mode
schedule"""


def source(script):
    return (ROOT / f"{script}.py").read_text()


@functools.cache
def blocks(script):
    """{name: source} of the script's top-level definitions, assignments, Agent's methods and the main guard."""
    text = source(script)
    lines = text.splitlines(keepends=True)

    def segment(node):  # decorators included
        start = min([node.lineno] + [d.lineno for d in getattr(node, "decorator_list", [])])
        return "".join(lines[start - 1:node.end_lineno])

    out = {}
    for node in ast.parse(text).body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            out[node.name] = segment(node)
            if node.name == "Agent":
                out.update({f"Agent.{m.name}": segment(m) for m in node.body if isinstance(m, ast.FunctionDef)})
        elif isinstance(node, ast.Assign) and isinstance(node.targets[0], ast.Name):
            out[node.targets[0].id] = segment(node)
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):  # DEFAULTS: dict[...] = ...
            out[node.target.id] = segment(node)
        elif isinstance(node, ast.If) and "__main__" in segment(node.test):
            out["<main guard>"] = segment(node)
    return out


@pytest.mark.parametrize("name", SHARED)
def test_shared_blocks_are_the_same_text_in_every_script(name):
    texts = {script: blocks(script).get(name) for script in SCRIPTS}
    missing = [s for s, t in texts.items() if t is None]
    assert not missing, f"{name} missing from {missing}"
    reference = texts["cic_ddpg"]
    differ = {s: "".join(difflib.unified_diff(reference.splitlines(True), t.splitlines(True), "cic_ddpg", s, n=0))
              for s, t in texts.items() if t != reference}
    assert not differ, f"{name} differs from cic_ddpg.py's:\n" + "\n".join(differ.values())


def test_the_blocks_a_script_may_change_are_the_only_others():
    """Every top-level block is either shared or one of the algorithm's own, so a new shared block cannot slip
    out of the comparison above unnoticed."""
    own = {"Args", "Agent", "Agent.__init__", "Agent.update_representation", "Agent.intrinsic_reward",
           "Agent.representation_and_reward", "Agent.modules", "Agent.pretrained", "sample_skill", "sweep_skills",
           "skill_for_step", "maze_rollouts", "maze_report", "resolve_algorithm", "check_finite", "ARCHITECTURE",
           "DEFAULTS"}
    extra = {"husd_ddpg": {"CIC", "cpc_loss", "raw_skill_scale", "URLB_LAMBDA"}, "cic_ddpg": {"CIC", "cpc_loss"},
             "apt_ddpg": {"ICM", "icm_loss"}, "becl_ddpg": {"BeCL", "becl_loss"},
             "moss_ddpg": {"CIC", "cpc_loss", "part_steps", "is_control", "control_rows"}}
    for script in SCRIPTS:
        unexpected = set(blocks(script)) - set(SHARED) - own - extra[script]
        assert not unexpected, f"{script}: {sorted(unexpected)} are neither shared nor its own"


@pytest.mark.parametrize("script", [s for s in SCRIPTS if s != "cic_ddpg"])
def test_diff_against_cic_stays_small(script):
    diff = difflib.unified_diff(source("cic_ddpg").splitlines(), source(script).splitlines(), n=0, lineterm="")
    changed = [line for line in diff if line[:1] in "+-" and not line.startswith(("+++", "---"))]
    assert len(changed) <= DIFF_BOUND[script], f"diff cic_ddpg.py {script}.py: {len(changed)} lines"


@pytest.mark.parametrize("script", SCRIPTS)
def test_main_fits_on_two_screens_and_plumbing_comes_last(script):
    text = source(script)
    main = blocks(script)["main"]
    assert len(main.splitlines()) <= 90  # the checkpoint step and the run's end are helpers
    plumbing = text.index("# PLUMBING")
    for name in ("Agent", "ReplayBuffer", "main", "evaluate"):  # the algorithm reads before the plumbing
        assert text.index(f"\nclass {name}" if name[0].isupper() else f"\ndef {name}(") < plumbing, name
    for name in ("resolve", "open_run_dir", "save_checkpoint", "RunLog"):
        assert text.index(f"\ndef {name}(" if name[0].islower() else f"\nclass {name}") > plumbing, name


@pytest.mark.parametrize("script", SCRIPTS)
def test_the_readers_map_points_at_what_exists(script):
    doc = ast.get_docstring(ast.parse(source(script)))
    names = set(blocks(script))
    cited = re.findall(r"`([A-Za-z_][\w.]*)`", doc)
    assert cited, "the docstring names where the algorithm lives"
    for name in cited:
        if name.startswith("mmd."):
            assert hasattr(mmd, name[4:]), name
        else:
            assert name in names or f"Agent.{name}" in names, f"{script}'s map names {name}, which it does not define"
    refs = re.findall(r"`mmd\.(\w+)` \(mmd\.py:(\d+)-(\d+)\)", doc.replace("\n  ", " "))
    assert refs or "import mmd" not in source(script), "the map cites the lines of mmd.py it uses"
    tree = {n.name: n for n in ast.parse((ROOT / "mmd.py").read_text()).body if hasattr(n, "name")}
    for name, start, end in refs:
        assert (tree[name].lineno, tree[name].end_lineno) == (int(start), int(end)), f"mmd.{name} moved"
