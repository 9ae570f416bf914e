"""Exact agreement across machines: the reference run of results/repro/ rerun here with the switch.

results/repro/README.md gives the reference's command, its environment variables first (the switch). The slow
test reruns the command's first frames in a subprocess and asks for the same eval.csv rows, digit for digit. On
the machine that made the reference it must pass; on another CPU it checks whether the switch makes the two
agree, and a failure names both CPUs. `python tests/test_repro.py` prints this machine's CPU as the
reference's cpu.json records it.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import os
import platform
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
REPRO = ROOT / "results" / "repro"
REF = REPRO / "walker_stand_ddpg_seed0"
FRAMES = 4500
"""frames rerun: the reference's evaluations at 1,500 and 3,000 frames (before the first update, at 4,000) and
at 4,500 (after 251 updates)"""
ISA = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512_bf16", "avx512_fp16", "amx_bf16", "amx_tile")
"""the instruction-set flags the libraries' dispatch looks at, as /proc/cpuinfo spells them"""
SAME_KIND = ("vendor_id", "model_name", "family_model_stepping", "isa", "libc")
"""what two machines share when they are the same kind for this test"""


def cpu() -> dict:
    """This machine's CPU (vendor, model name, family/model/stepping, instruction-set flags, from Linux's
    /proc/cpuinfo; elsewhere what `platform` knows) and its C library, whose maths functions decide results
    too."""
    libc = " ".join(platform.libc_ver()).strip() or None
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return {"model_name": platform.processor() or platform.machine(), "isa": [], "libc": libc}
    field = dict(re.findall(r"^([^\t:]+?)\s*:\s*(.*)$", text.split("\n\n")[0], flags=re.M))
    flags = field.get("flags", "").split()
    return {"vendor_id": field.get("vendor_id"), "model_name": field.get("model name"),
            "family_model_stepping": [field.get("cpu family"), field.get("model"), field.get("stepping")],
            "logical_cpus": text.count("processor\t:"), "isa": [f for f in ISA if f in flags], "libc": libc,
            "flags": " ".join(flags)}


def describe(c: dict) -> str:
    return (f"{c.get('model_name')} ({c.get('vendor_id')}, family/model/stepping {c.get('family_model_stepping')}; "
            f"{' '.join(c.get('isa', [])) or 'none of ' + ' '.join(ISA)}; {c.get('libc')})")


def documented_command() -> tuple[dict[str, str], list[str]]:
    """The switch (the environment variables) and the flags of the command in results/repro/README.md's first
    bash block."""
    block = re.search(r"```bash\n(.*?)```", (REPRO / "README.md").read_text(), flags=re.S).group(1)
    words = shlex.split(next(ln for ln in block.replace("\\\n", " ").splitlines() if "husd_ddpg.py" in ln))
    at = words.index("python")
    assert words[at + 1] == "husd_ddpg.py", words
    return dict(w.split("=", 1) for w in words[:at]), words[at + 2:]


def flag(flags: list[str], name: str) -> str:
    return flags[flags.index(name) + 1]


def with_flag(flags: list[str], name: str, value: str) -> list[str]:
    i = flags.index(name)
    return [*flags[: i + 1], value, *flags[i + 2:]]


def rows(path: Path) -> dict[int, tuple[str, str]]:
    with path.open() as f:
        return {int(r["frame"]): (r["episode_reward"], r["normalized_score"]) for r in csv.DictReader(f)}


def mismatch(env: dict, ref: dict, here: dict, ref_cpu: dict, this_cpu: dict, ref_config: dict,
             config: dict) -> str:
    """The failure message: the rows side by side, both CPUs, commits and library versions, and what a
    difference means."""
    same = all(ref_cpu.get(k) == this_cpu.get(k) for k in SAME_KIND)
    return "\n".join([
        f"{REF.relative_to(ROOT)} did not reproduce with {' '.join(f'{k}={v}' for k, v in env.items())}:",
        *[f"  frame {f}: reference {ref[f][0]}, here {here.get(f, ('missing',))[0]}" for f in ref],
        f"reference made on: {describe(ref_cpu)}; commit {ref_config['git_commit']}, {ref_config['versions']}",
        f"this machine:      {describe(this_cpu)}; commit {config['git_commit']}, {config['versions']}",
        "the same kind of CPU: the code or a library changed what is computed" if same else
        "different CPUs: the switch does not make these two agree (record it in results/repro/README.md)"])


def test_documented_command_made_the_reference():
    """The README's command is the committed run's: the switch is set and the flags are its config.json's; the
    rerun's frames end on one of its evaluations, after the first update."""
    env, flags = documented_command()
    assert {"MKL_CBWR", "ATEN_CPU_CAPABILITY"} <= set(env), env
    config = json.loads((REF / "config.json").read_text())
    assert flag(flags, "--run-dir") == config["run_dir"] == str(REF.relative_to(ROOT))
    for name in ("seed", "hidden_dim", "batch_size", "num_train_frames", "eval_every_frames", "num_eval_episodes",
                 "threads"):
        assert int(flag(flags, "--" + name.replace("_", "-"))) == config[name], name
    assert config["num_seed_frames"] < FRAMES < config["num_train_frames"]
    assert FRAMES in rows(REF / "eval.csv") and set(json.loads((REF / "cpu.json").read_text())) >= set(SAME_KIND)


def test_a_mismatch_names_both_cpus():
    env, ref_cpu = {"MKL_CBWR": "COMPATIBLE"}, json.loads((REF / "cpu.json").read_text())
    other = {**ref_cpu, "vendor_id": "GenuineIntel", "model_name": "Some Xeon", "isa": ["avx2", "avx512f"]}
    config = {"git_commit": "abc", "versions": {"torch": "x"}}
    text = mismatch(env, {1500: ("1.0", "0.1")}, {1500: ("1.5", "0.2")}, ref_cpu, other, config, config)
    assert ref_cpu["model_name"] in text and "Some Xeon" in text and "reference 1.0, here 1.5" in text
    assert "different CPUs" in text
    assert "the same kind of CPU" in mismatch(env, {1500: ("1.0", "0.1")}, {}, ref_cpu, ref_cpu, config, config)


def fingerprints():
    """results/repro/fingerprint.py as a module, and the lines of fingerprints.jsonl."""
    spec = importlib.util.spec_from_file_location("fingerprint", REPRO / "fingerprint.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module, [json.loads(ln) for ln in module.LINES.read_text().splitlines()]


def test_fingerprints_agree_with_the_reference_and_the_readme():
    """fingerprints.jsonl's `switch` lines ran the reference's first 4,500 frames under its switch (one evaluation
    at the end instead of three): they end with its evaluation at 4,500. Every setting run twice gave the same bits
    both times. README.md shows the table that `fingerprint.py --table` makes of the lines."""
    module, lines = fingerprints()
    env, _ = documented_command()
    switch = [r for r in lines if r["name"] == "switch"]
    assert switch and all(r["env"] == env and r["threads"] == 1 and r["frames"] == FRAMES for r in switch)
    assert {r["eval"][-1] for r in switch} == {f"{FRAMES},{','.join(rows(REF / 'eval.csv')[FRAMES])}"}
    names = [r["name"] for r in lines]
    for name in {n for n in names if names.count(n) > 1}:
        assert len({r["weights"] for r in lines if r["name"] == name}) == 1, name
    assert module.table(lines) in (REPRO / "README.md").read_text()


def test_other_cpus_fingerprints_are_as_the_readme_says():
    """Each fingerprints_family<N>.jsonl: the fingerprints of another CPU kind than the reference's, named in
    README.md's "CPUs checked"; where the test passes there, its `switch` lines end with the reference's
    switch weights and evaluations."""
    _, ref = fingerprints()
    ref_switch = {r["weights"] for r in ref if r["name"] == "switch"}
    readme = (REPRO / "README.md").read_text()
    checked = readme.split("## CPUs checked", 1)[1]
    others = sorted(REPRO.glob("fingerprints_family*.jsonl"))
    assert others
    for path in others:
        lines = [json.loads(ln) for ln in path.read_text().splitlines()]
        family = path.stem.removeprefix("fingerprints_family")
        assert lines and all(f"family/model/stepping {family}/" in r["cpu"] for r in lines), path.name
        assert all(r["cpu"] != ref[0]["cpu"] for r in lines) and path.name in checked
        assert f"family {family}," in checked
        switch = [r for r in lines if r["name"] == "switch"]
        assert {r["weights"] for r in switch} == ref_switch, path.name
        assert {r["eval"][-1] for r in switch} == {f"{FRAMES},{','.join(rows(REF / 'eval.csv')[FRAMES])}"}


@pytest.mark.slow
def test_reference_run_reproduces_exactly_with_the_switch(tmp_path):
    """Rerun the reference's first FRAMES frames with its switch: every evaluation so far matches to the last
    printed digit."""
    env, flags = documented_command()
    flags = with_flag(with_flag(flags, "--num-train-frames", str(FRAMES)), "--run-dir", str(tmp_path / "run"))
    out = subprocess.run([sys.executable, str(ROOT / "husd_ddpg.py"), *flags], cwd=ROOT, env={**os.environ, **env},
                         capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]
    ref = {f: v for f, v in rows(REF / "eval.csv").items() if f <= FRAMES}
    here = rows(tmp_path / "run" / "eval.csv")
    if here != ref:
        pytest.fail(mismatch(env, ref, here, json.loads((REF / "cpu.json").read_text()), cpu(),
                             json.loads((REF / "config.json").read_text()),
                             json.loads((tmp_path / "run" / "config.json").read_text())))


if __name__ == "__main__":
    print(json.dumps(cpu(), indent=2))
