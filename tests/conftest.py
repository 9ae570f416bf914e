"""Test-wide settings: no W&B, a headless matplotlib backend."""

import os

os.environ.setdefault("WANDB_MODE", "disabled")
os.environ.setdefault("MPLBACKEND", "Agg")
