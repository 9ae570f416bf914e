"""The project's tools: the study launchers, reports, benchmarks and the docs' generated text.

The algorithms (`*_ddpg.py`) and the modules they share (`mmd.py`, `maze_env.py`, `urlb_env.py`) stay at the
repository root; every tool runs from the root as a module, e.g. `python -m tools.urlb_report --help`.
"""
