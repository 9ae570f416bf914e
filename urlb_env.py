"""The 12 URLB tasks (Laskin et al. 2021) as gymnasium environments on dm_control.

`make_env(name, seed)` takes a task (`walker_stand`, ..., `jaco_reach_bottom_right`) or a domain
(`walker`, `quadruped`, `jaco`: its pretraining task). Observations are the dm_control observation dict
flattened in dict order (float32: 24 / 78 / 55), actions are in [-1, 1] (6 / 12 / 9) and rescaled to the
actuators' ranges, episodes are truncated after 1000 / 1000 / 250 steps, `reward` is the task reward, and
`env.unwrapped.physics` is the dm_control physics. dm_control provides walker stand/walk/run and
quadruped walk/run; walker_flip, quadruped_stand/jump and the four jaco reach tasks are built here from
dm_control's own models, `rewards.tolerance`, and the `composer` / `manipulation` parts (Jaco arm and
hand, Duplo brick, prop placer). See docs/urlb.md, "The 12 tasks: `urlb_env.py`", for every formula and constant.
"""

from __future__ import annotations

import ctypes.util
import os
from pathlib import Path

MUJOCO_GL_VALUES = ("egl", "osmesa", "glfw", "", "on", "enable", "enabled", "true", "1", "off", "disable", "disabled",
                    "false", "0")
"""the values of MUJOCO_GL that both MuJoCo and dm_control accept ("" and on ... 1: glfw; off ... 0: no rendering)"""


def check_mujoco_gl() -> None:
    """A MUJOCO_GL that MuJoCo or dm_control would refuse with a traceback on import is one clear ValueError."""
    value = os.environ.get("MUJOCO_GL", "")
    if value not in MUJOCO_GL_VALUES:
        raise ValueError(f"MUJOCO_GL={value!r} is not a rendering backend MuJoCo and dm_control know; allowed: egl, "
                         "osmesa or glfw, or MUJOCO_GL unset (the default: egl where libEGL exists, else osmesa)")


# Rendering backend for videos: a default only, never forced (egl where libEGL exists, else osmesa).
# It must be chosen before dm_control is imported; with neither library present nothing is set.
if "MUJOCO_GL" not in os.environ:
    if ctypes.util.find_library("EGL"):
        os.environ.setdefault("MUJOCO_GL", "egl")
    elif ctypes.util.find_library("OSMesa"):
        os.environ.setdefault("MUJOCO_GL", "osmesa")
check_mujoco_gl()

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import OpenGL.error  # noqa: E402  (PyOpenGL, dm_control's rendering dependency)
from dm_control import composer, suite  # noqa: E402
from dm_control.entities import props  # noqa: E402
from dm_control.manipulation import reach  # noqa: E402
from dm_control.manipulation.shared import arenas, constants, observations, robots, workspaces  # noqa: E402
from dm_control.rl import control  # noqa: E402
from dm_control.suite import common, quadruped, walker  # noqa: E402
from dm_control.utils import rewards  # noqa: E402

DOMAINS: dict[str, tuple[str, ...]] = {
    "walker": ("walker_stand", "walker_walk", "walker_run", "walker_flip"),
    "quadruped": ("quadruped_stand", "quadruped_walk", "quadruped_run", "quadruped_jump"),
    "jaco": ("jaco_reach_top_left", "jaco_reach_top_right", "jaco_reach_bottom_left", "jaco_reach_bottom_right"),
}
"""Each domain's four downstream tasks."""
TASKS: tuple[str, ...] = tuple(t for tasks in DOMAINS.values() for t in tasks)
EPISODE_STEPS: dict[str, int] = {"walker": 1000, "quadruped": 1000, "jaco": 250}
"""Steps per episode of each domain's tasks (episodes end by time limit only)."""
PRETRAIN_TASKS: dict[str, str] = {"walker": "walker_stand", "quadruped": "quadruped_walk",
                                  "jaco": "jaco_reach_top_left"}
"""The environment a domain is pretrained in (its task reward is logged, never used)."""
EXPERT_SCORES: dict[str, dict[str, float]] = {
    # HUSD paper, Table 4 "Expert" row (DDPG, 2M frames, from Laskin et al. 2022)
    "husd": {"walker_flip": 662, "walker_run": 796, "walker_stand": 984, "walker_walk": 971,
             "quadruped_jump": 888, "quadruped_run": 888, "quadruped_stand": 920, "quadruped_walk": 866,
             "jaco_reach_bottom_left": 193, "jaco_reach_bottom_right": 203, "jaco_reach_top_left": 191,
             "jaco_reach_top_right": 223},
    # URLB's published table differs in walker_flip only
    "urlb": {"walker_flip": 799, "walker_run": 796, "walker_stand": 984, "walker_walk": 971,
             "quadruped_jump": 888, "quadruped_run": 888, "quadruped_stand": 920, "quadruped_walk": 866,
             "jaco_reach_bottom_left": 193, "jaco_reach_bottom_right": 203, "jaco_reach_top_left": 191,
             "jaco_reach_top_right": 223},
}
"""Expert returns that normalise finetuning scores, by table."""

WALKER_SPIN_SPEED = 5.0
"""walker_flip: angular momentum (about y) at which the flip term saturates."""
QUADRUPED_JUMP_HEIGHT = 1.0
"""quadruped_jump: torso centre-of-mass height at which the jump term saturates."""
QUADRUPED_FLOOR = 10
"""quadruped_stand/jump floor size (as the suite's walk)."""
JACO_TARGETS = {"top_left": (-0.09, 0.09), "top_right": (0.09, 0.09), "bottom_left": (-0.09, -0.09),
                "bottom_right": (0.09, -0.09)}
"""(x, y) of the Duplo brick for each jaco reach task; z = 0.001, random z-rotation."""
JACO_TIME_LIMIT = 10.0
"""seconds per jaco episode (250 control steps of 0.04 s)."""


class RenderingUnavailable(OSError):
    """Offscreen rendering (videos, skill pictures) needs an OpenGL backend, EGL or OSMesa, and none works here."""


RENDERING_HINT = ("videos and pictures need offscreen OpenGL: EGL (Debian: apt-get install libegl1) or OSMesa "
                  "(apt-get install libosmesa6), chosen with MUJOCO_GL=egl or MUJOCO_GL=osmesa")


def canonical(name: str) -> str:
    """Lower-cased task name; a domain name maps to its pretraining task. Unknown names raise ValueError."""
    key = str(name).lower()
    if key in PRETRAIN_TASKS:
        return PRETRAIN_TASKS[key]
    if key not in TASKS:
        raise ValueError(f"unknown URLB task {name!r}; allowed: {', '.join(TASKS)} or a domain "
                         f"({', '.join(DOMAINS)})")
    return key


def domain_of(name: str) -> str:
    return canonical(name).split("_")[0]


def pretrain_task(name: str) -> str:
    """The pretraining task of `name`'s domain."""
    return PRETRAIN_TASKS[domain_of(name)]


def expert_score(task: str, table: str = "husd") -> float:
    if table not in EXPERT_SCORES:
        raise ValueError(f"unknown expert table {table!r}; allowed: {', '.join(EXPERT_SCORES)}")
    return float(EXPERT_SCORES[table][canonical(task)])


# ---------------------------------------------------------------------------------------------
# The seven tasks dm_control does not ship
# ---------------------------------------------------------------------------------------------
class WalkerFlip(walker.PlanarWalker):
    """stand * (5 * move + 1) / 6 with move = clip(L / 5, 0, 1), L the torso's angular momentum about y."""

    def get_reward(self, physics):
        standing = rewards.tolerance(physics.torso_height(), bounds=(walker._STAND_HEIGHT, float("inf")),
                                     margin=walker._STAND_HEIGHT / 2)
        upright = (1 + physics.torso_upright()) / 2
        stand = (3 * standing + upright) / 4
        spin = physics.named.data.subtree_angmom["torso"][1]
        move = rewards.tolerance(spin, bounds=(WALKER_SPIN_SPEED, float("inf")), margin=WALKER_SPIN_SPEED,
                                 value_at_margin=0, sigmoid="linear")
        return stand * (5 * move + 1) / 6


def quadruped_upright(physics) -> float:
    """(1 + torso_zz) / 2: linear tolerance of the torso's z-axis projection, bounds (1, inf), margin 2."""
    return rewards.tolerance(physics.torso_upright(), bounds=(1.0, float("inf")), sigmoid="linear", margin=2.0,
                             value_at_margin=0)


class QuadrupedStand(quadruped.Move):
    """Reward = upright. Initial state as the suite's walk/run (random orientation, dropped without contact)."""

    def __init__(self, random=None):
        super().__init__(desired_speed=0.0, random=random)

    def get_reward(self, physics):
        return quadruped_upright(physics)


class QuadrupedJump(quadruped.Move):
    """Reward = upright * jump_up, jump_up = linear tolerance of the torso subtree's centre-of-mass height,
    bounds (1, inf), margin 1, value 0.5 at the margin (= clip(0.5 + 0.5 z, 0, 1))."""

    def __init__(self, random=None):
        super().__init__(desired_speed=0.0, random=random)

    def get_reward(self, physics):
        com_z = physics.named.data.sensordata["center_of_mass"][2]
        jump_up = rewards.tolerance(com_z, bounds=(QUADRUPED_JUMP_HEIGHT, float("inf")), sigmoid="linear",
                                    margin=QUADRUPED_JUMP_HEIGHT, value_at_margin=0.5)
        return quadruped_upright(physics) * jump_up


def _walker(task: str, random: np.random.RandomState):
    if task != "flip":
        return suite.load("walker", task, task_kwargs={"random": random})
    physics = walker.Physics.from_xml_string(*walker.get_model_and_assets())
    return control.Environment(physics, WalkerFlip(move_speed=0, random=random),
                               time_limit=walker._DEFAULT_TIME_LIMIT, control_timestep=walker._CONTROL_TIMESTEP)


def _quadruped(task: str, random: np.random.RandomState):
    if task in ("walk", "run"):
        return suite.load("quadruped", task, task_kwargs={"random": random})
    physics = quadruped.Physics.from_xml_string(quadruped.make_model(floor_size=QUADRUPED_FLOOR), common.ASSETS)
    cls = QuadrupedStand if task == "stand" else QuadrupedJump
    return control.Environment(physics, cls(random=random), time_limit=quadruped._DEFAULT_TIME_LIMIT,
                               control_timestep=quadruped._CONTROL_TIMESTEP)


def _jaco(target: str, random: np.random.RandomState):
    """dm_control's Reach task with the Duplo brick's placement fixed to one corner."""
    x, y = JACO_TARGETS[target]
    z = 0.001
    workspace = reach._ReachWorkspace(target_bbox=workspaces.BoundingBox(lower=(x, y, z), upper=(x, y, z)),
                                      tcp_bbox=workspaces.BoundingBox(lower=(-0.1, -0.1, 0.2), upper=(0.1, 0.1, 0.4)),
                                      arm_offset=robots.ARM_OFFSET)
    settings = observations.PERFECT_FEATURES
    task = reach.Reach(arena=arenas.Standard(), arm=robots.make_arm(obs_settings=settings),
                       hand=robots.make_hand(obs_settings=settings),
                       prop=props.Duplo(observable_options=observations.make_options(
                           settings, observations.FREEPROP_OBSERVABLES)),
                       obs_settings=settings, workspace=workspace, control_timestep=constants.CONTROL_TIMESTEP)
    return composer.Environment(task, time_limit=JACO_TIME_LIMIT, random_state=random,
                                strip_singleton_obs_buffer_dim=True)


# ---------------------------------------------------------------------------------------------
# The gymnasium wrapper
# ---------------------------------------------------------------------------------------------
class URLBEnv(gym.Env):
    """A dm_control environment behind the gymnasium API (see the module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, task: str, seed: int | None = None, capture_video: bool = False,
                 video_dir: str | Path | None = None, render_size: int = 84):
        self.task = canonical(task)
        self.domain = domain_of(self.task)
        # One RandomState object, owned here and shared by reference with the dm_control task:
        # reseeding it in place (reset(seed=...)) reseeds the task.
        self._random = np.random.RandomState(seed)
        rest = self.task.split("_", 1)[1]
        build = {"walker": _walker, "quadruped": _quadruped, "jaco": lambda t, r: _jaco(t[len("reach_"):], r)}
        self._env = build[self.domain](rest, self._random)
        spec = self._env.action_spec()
        self._low, self._high = spec.minimum.astype(np.float64), spec.maximum.astype(np.float64)
        dim = sum(int(np.prod(s.shape)) for s in self._env.observation_spec().values())
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(dim,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=spec.shape, dtype=np.float32)
        self.render_mode = "rgb_array"
        self.render_size = render_size
        self.capture_video = capture_video
        self.video_dir = Path(video_dir) if video_dir is not None else None
        self._frames: list[np.ndarray] = []
        self._episode = 0
        if capture_video:
            self.render()  # no OpenGL: fail now, not at the first evaluation

    @property
    def max_episode_steps(self) -> int:
        return EPISODE_STEPS[self.domain]

    @property
    def physics(self):
        return self._env.physics

    def rng_state(self):
        """The state of the task's random stream (for exact resumption of a run)."""
        return self._random.get_state()

    def set_rng_state(self, state) -> None:
        self._random.set_state(state)

    def _flat(self, obs: dict) -> np.ndarray:
        return np.concatenate([np.asarray(v, dtype=np.float32).reshape(-1) for v in obs.values()])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._random.seed(seed)
        self._flush_video()
        ts = self._env.reset()
        self._record()
        return self._flat(ts.observation), {}

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        if a.shape != self.action_space.shape:
            raise ValueError(f"{self.task}: action must have shape {self.action_space.shape}, got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"{self.task}: action contains NaN or inf; allowed range [-1, 1]")
        a = np.clip(a, -1.0, 1.0)
        raw = self._low + (a + 1.0) * 0.5 * (self._high - self._low)
        ts = self._env.step(raw)
        self._record()
        reward = float(ts.reward) if ts.reward is not None else 0.0
        return self._flat(ts.observation), reward, False, bool(ts.last()), {"discount": ts.discount}

    def render(self):
        """(render_size, render_size, 3) uint8 frame; RenderingUnavailable where no OpenGL backend works."""
        camera = 0 if self.domain != "quadruped" else 2  # quadruped: the egocentric tracking camera
        try:
            return self.physics.render(height=self.render_size, width=self.render_size, camera_id=camera)
        except (ImportError, RuntimeError, mujoco.FatalError, OpenGL.error.Error) as e:  # how a missing GL shows
            why = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise RenderingUnavailable(f"offscreen rendering failed with MUJOCO_GL="
                                       f"{os.environ.get('MUJOCO_GL', '(unset)')} ({why}); {RENDERING_HINT}") from e

    def _record(self) -> None:
        if self.capture_video:
            self._frames.append(self.render())

    def _flush_video(self) -> None:
        """Write the finished episode's frames as an animated GIF (Pillow) into `video_dir`."""
        if not (self.capture_video and self._frames and self.video_dir is not None):
            self._frames = []
            return
        from PIL import Image

        self.video_dir.mkdir(parents=True, exist_ok=True)
        images = [Image.fromarray(f) for f in self._frames]
        images[0].save(self.video_dir / f"{self.task}_episode{self._episode:04d}.gif", save_all=True,
                       append_images=images[1:], duration=int(1000 / self.metadata["render_fps"]), loop=0)
        self._frames = []
        self._episode += 1

    def close(self) -> None:
        self._flush_video()
        self._env.close()


def make_env(name: str, seed: int | None = None, capture_video: bool = False,
             video_dir: str | Path | None = None) -> URLBEnv:
    """A URLB task (or a domain: its pretraining task) as a gymnasium env; unknown names raise ValueError."""
    return URLBEnv(name, seed=seed, capture_video=capture_video, video_dir=video_dir)
