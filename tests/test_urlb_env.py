"""urlb_env.py: the 12 URLB tasks and 3 domains; dimensions, episode lengths, custom rewards against their
formulas recomputed from the physics, brick placement, determinism, errors, video."""

import ast
import math
import re
from pathlib import Path

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import urlb_env

DIMS = {"walker": (24, 6, 1000), "quadruped": (78, 12, 1000), "jaco": (55, 9, 250)}


def test_task_tables():
    assert len(urlb_env.TASKS) == 12 and set(urlb_env.DOMAINS) == {"walker", "quadruped", "jaco"}
    for table in ("husd", "urlb"):
        assert set(urlb_env.EXPERT_SCORES[table]) == set(urlb_env.TASKS)
    assert urlb_env.expert_score("walker_flip") == 662 and urlb_env.expert_score("walker_flip", "urlb") == 799
    assert urlb_env.canonical("Walker") == "walker_stand" and urlb_env.domain_of("jaco_reach_top_left") == "jaco"


@pytest.mark.parametrize("name", list(urlb_env.TASKS) + list(urlb_env.DOMAINS))
def test_every_name_builds_resets_and_steps(name):
    env = urlb_env.make_env(name, seed=0)
    obs_dim, act_dim, _ = DIMS[urlb_env.domain_of(name)]
    obs, info = env.reset(seed=0)
    assert obs.shape == (obs_dim,) and obs.dtype == np.float32 and env.action_space.shape == (act_dim,)
    rng = np.random.default_rng(0)
    for _ in range(100):
        obs, r, term, trunc, _ = env.step(rng.uniform(-1, 1, act_dim))
        assert np.isfinite(obs).all() and 0.0 <= r <= 1.0 and not term and not trunc
    assert env.unwrapped.physics is not None


@pytest.mark.parametrize("name", ["walker_flip", "quadruped_jump", "jaco_reach_top_right"])
def test_episode_length_and_checker(name):
    env = urlb_env.make_env(name, seed=1)
    check_env(env, skip_render_check=True)
    env.reset(seed=1)
    steps, trunc = 0, False
    while not trunc:
        _, _, term, trunc, _ = env.step(np.zeros(env.action_space.shape))
        steps += 1
        assert not term
    assert steps == DIMS[urlb_env.domain_of(name)][2] == env.max_episode_steps


def random_steps(env, n, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield env.step(rng.uniform(-1, 1, env.action_space.shape))


def test_walker_flip_reward_formula():
    env = urlb_env.make_env("walker_flip", seed=3)
    env.reset(seed=3)
    moves = []
    for _, r, *_ in random_steps(env, 300):
        ph = env.unwrapped.physics
        h, zz = ph.named.data.xpos["torso", "z"], ph.named.data.xmat["torso", "zz"]
        # tolerance(h, (1.2, inf), margin 0.6), gaussian with value 0.1 at the margin
        standing = 1.0 if h >= 1.2 else math.exp(-0.5 * ((1.2 - h) / 0.6 * math.sqrt(-2 * math.log(0.1))) ** 2)
        stand = (3 * standing + (1 + zz) / 2) / 4
        move = min(max(ph.named.data.subtree_angmom["torso"][1] / 5, 0.0), 1.0)
        moves.append(move)
        assert r == pytest.approx(stand * (5 * move + 1) / 6, abs=1e-9)
    assert max(moves) > 0  # the spin term was exercised


@pytest.mark.parametrize("task", ["quadruped_stand", "quadruped_jump"])
def test_quadruped_reward_formulas(task):
    env = urlb_env.make_env(task, seed=4)
    env.reset(seed=4)
    for _, r, *_ in random_steps(env, 200):
        ph = env.unwrapped.physics
        upright = (1 + ph.named.data.xmat["torso", "zz"]) / 2
        if task == "quadruped_stand":
            assert r == pytest.approx(upright, abs=1e-9)
        else:
            com_z = ph.named.data.subtree_com["torso"][2]  # from mjData, not the sensor
            assert r == pytest.approx(upright * min(max(0.5 + 0.5 * com_z, 0.0), 1.0), abs=1e-9)


@pytest.mark.parametrize("target,xy", list(urlb_env.JACO_TARGETS.items()))
def test_jaco_brick_position_and_reach_reward(target, xy):
    env = urlb_env.make_env(f"jaco_reach_{target}", seed=5)
    obs, _ = env.reset(seed=5)
    ph, task = env.unwrapped.physics, env.unwrapped._env.task
    brick = ph.bind(task._target).xpos
    np.testing.assert_allclose(brick[:2], xy, atol=2e-3)
    np.testing.assert_allclose(obs[-3:-1], xy, atol=2e-3)  # the brick position is the last observation
    assert abs(brick[2]) < 0.03 and abs(obs[-1]) < 0.03  # settled on the floor
    tcp = ph.bind(task._hand.tool_center_point).xpos
    assert -0.1 - 1e-3 <= tcp[0] <= 0.1 + 1e-3 and 0.2 - 1e-3 <= tcp[2] <= 0.4 + 1e-3
    for _, r, *_ in random_steps(env, 60):
        d = np.linalg.norm(ph.bind(task._hand.tool_center_point).xpos - ph.bind(task._target).xpos)
        x = max(d - 0.05, 0.0) / 0.05
        assert r == pytest.approx(math.exp(-0.5 * (x * math.sqrt(-2 * math.log(0.1))) ** 2), abs=1e-9)


@pytest.mark.parametrize("name", ["walker_run", "quadruped_stand", "jaco_reach_bottom_left"])
def test_seeding_is_reproducible(name):
    def rollout(seed):
        env = urlb_env.make_env(name, seed=seed)
        obs, _ = env.reset(seed=seed)
        out = [obs] + [np.r_[o, r] for o, r, *_ in random_steps(env, 50, seed=9)]
        return np.concatenate(out)

    a, b, c = rollout(7), rollout(7), rollout(8)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_rng_state_roundtrip():
    env = urlb_env.make_env("walker_walk", seed=0)
    env.reset(seed=0)
    state = env.unwrapped.rng_state()
    first, _ = env.reset()
    env.unwrapped.set_rng_state(state)
    again, _ = env.reset()
    np.testing.assert_array_equal(first, again)


def test_errors():
    with pytest.raises(ValueError, match="allowed: walker_stand"):
        urlb_env.make_env("walker_backflip")
    env = urlb_env.make_env("walker_stand", seed=0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(6,\)"):
        env.step(np.zeros(5))
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.full(6, np.nan))
    with pytest.raises(ValueError, match="expert table"):
        urlb_env.expert_score("walker_stand", "mine")


def test_video_frames(tmp_path):
    try:
        env = urlb_env.make_env("walker_stand", seed=0, capture_video=True, video_dir=tmp_path)
    except urlb_env.RenderingUnavailable as e:  # no OpenGL backend on this machine; any other error fails
        pytest.skip(str(e))
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.zeros(6))
    frame = env.render()
    assert frame.shape == (84, 84, 3) and frame.dtype == np.uint8 and frame.std() > 0
    env.close()
    gifs = list(tmp_path.glob("*.gif"))
    assert len(gifs) == 1 and gifs[0].stat().st_size > 1000


def test_the_docstring_points_at_a_section_that_exists():
    root = Path(urlb_env.__file__).parent
    doc = " ".join(ast.get_docstring(ast.parse(Path(urlb_env.__file__).read_text())).split())
    page, section = re.search(r'See (docs/\S+\.md), "([^"]+)"', doc).groups()
    assert f"\n## {section}\n" in (root / page).read_text()
