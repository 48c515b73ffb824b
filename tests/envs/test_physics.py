"""Real contact physics: determinism, exact state restore, the assembly check, insertion and screwing."""

import numpy as np
import pytest

from lerobot_juicer.envs.expert import make_expert, run_episode
from lerobot_juicer.envs.furniture import square_table as st
from lerobot_juicer.geometry import make_pose, mat_to_rot6d, rot_y, rot_z
from tests.envs.conftest import hold_action

LEG = st.LEGS[3]


def expert_actions(env, seed, n):
    env.reset(seed=seed)
    expert = make_expert("one_leg")
    expert.reset(env, np.random.default_rng(seed))
    actions = []
    for _ in range(n):
        a = expert.act()
        actions.append(a)
        env.step(a)
    return actions


def test_seeded_reset_and_rollout_are_bit_identical(make_env):
    a, b = make_env(), make_env()
    obs_a, _ = a.reset(seed=7)
    obs_b, _ = b.reset(seed=7)
    for k in obs_a:
        np.testing.assert_array_equal(obs_a[k], obs_b[k])
    actions = expert_actions(a, 7, 60)
    b.reset(seed=7)
    for act in actions:
        b.step(act)
    np.testing.assert_array_equal(a.unwrapped.get_state(), b.unwrapped.get_state())
    # a later reset with the same seed is the same scene again; another seed is not
    np.testing.assert_array_equal(a.reset(seed=7)[0]["environment_state"], obs_b["environment_state"])
    assert not np.array_equal(a.reset(seed=8)[0]["environment_state"], obs_b["environment_state"])


@pytest.mark.parametrize("engaged", [False, True])  # before the thread engages, and after (an active weld)
def test_state_restore_replays_exactly(make_env, engaged):
    env = make_env()
    env.reset(seed=3)
    expert = make_expert("one_leg")
    expert.reset(env, np.random.default_rng(3))
    for _ in range(800):
        env.step(expert.act())
        if expert.phase == "insert" and (env.unwrapped.fastened_into(LEG) is not None) == engaged:
            break
    assert (env.unwrapped.fastened_into(LEG) is not None) == engaged
    saved = env.unwrapped.get_state()
    assert saved.dtype == np.float64 and saved.shape == (env.unwrapped.state_dim,)
    actions, states = [], []
    for _ in range(40):
        actions.append(expert.act())
        env.step(actions[-1])
        states.append(env.unwrapped.get_state())

    fresh = make_env()
    fresh.reset(seed=99)  # a different scene, overwritten by set_state
    fresh.unwrapped.set_state(saved)
    np.testing.assert_array_equal(fresh.unwrapped.get_state(), saved)
    for act, expected in zip(actions, states):
        fresh.step(act)
        np.testing.assert_array_equal(fresh.unwrapped.get_state(), expected)


def test_set_state_rejects_wrong_size(make_env):
    env = make_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.unwrapped.set_state(np.zeros(5))


def place_leg_in_hole(env, offset=(0, 0, 0), rot=np.eye(3), hole=0):
    u = env.unwrapped
    top = u.part_pose(st.TOP)
    target = top @ st.assembled_leg_poses()[hole] @ make_pose(offset, rot)
    u.set_part_pose(LEG, target)
    return target


@pytest.mark.parametrize(
    "offset, rot, screwed, expected",
    [
        ((0.001, 0.001, -0.001), np.eye(3), True, True),  # 1 mm off, fastened: assembled
        ((0.0, 0.0, 0.0), np.eye(3), True, True),
        ((0.008, 0.0, 0.0), np.eye(3), True, False),  # 8 mm off
        ((0.0, 0.008, 0.0), np.eye(3), True, False),
        ((0.0, 0.0, 0.0), rot_y(np.deg2rad(30)), True, False),  # 30 degrees about the leg axis
        ((0.0, 0.0, 0.0), np.eye(3), False, False),  # in place but not screwed in
    ],
)
def test_success_detection(make_env, offset, rot, screwed, expected):
    env = make_env()
    env.reset(seed=0)
    place_leg_in_hole(env, offset, rot, hole=2)
    env.unwrapped.fasten(LEG, "hole2", screwed=screwed)
    assert env.unwrapped.is_success() is expected


def test_unfastened_leg_in_place_is_not_success(make_env):
    env = make_env()
    env.reset(seed=0)
    place_leg_in_hole(env)
    assert env.unwrapped.fastened_into(LEG) is None
    assert not env.unwrapped.is_success()


def park_robot(env):
    a = hold_action(env)
    a[:3] = [0.35, -0.3, 0.35]
    for _ in range(25):
        env.step(a)
    return a


def tip_depth(env, hole=0):
    """Depth of leg4's peg tip below the top surface at the hole, and its lateral distance from the hole axis."""
    u = env.unwrapped
    top, leg = u.part_pose(st.TOP), u.part_pose(LEG)
    tip = leg[:3, :3] @ np.array(st.PEG_TIP) + leg[:3, 3]
    hx, hz = st.HOLE_XZ[hole]
    local = top[:3, :3].T @ (tip - top[:3, 3]) - np.array([hx, st.TOP_HALF[1], hz])
    return -local[1], np.hypot(local[0], local[2])


def drop_leg(env, offset, clearance_ok=True, steps=15):
    a = park_robot(env)
    # peg tip 2 mm into the hole when aligned, 1 mm above the surface when not
    lift = st.HOLE_DEPTH - 0.002 if clearance_ok else st.HOLE_DEPTH + 0.001
    place_leg_in_hole(env, (offset[0], lift + offset[1], offset[2]))
    for _ in range(steps):
        env.step(a)
    return a


def test_aligned_leg_inserts_to_the_thread_and_engages(make_env):
    env = make_env()
    env.reset(seed=0)
    drop_leg(env, (0, 0, 0))
    depth, lateral = tip_depth(env)
    assert depth == pytest.approx(0.006, abs=0.001)  # resting on the nut's stop: the thread start
    assert lateral < 0.001
    assert env.unwrapped.fastened_into(LEG).hole == "hole0"
    assert not env.unwrapped.is_success()  # inserted, not screwed


def test_misaligned_leg_does_not_insert(make_env):
    env = make_env()
    env.reset(seed=0)
    drop_leg(env, (0.008, 0, 0), clearance_ok=False)
    depth, lateral = tip_depth(env)
    assert depth < 0.001  # sitting on the plate
    assert env.unwrapped.fastened_into(LEG) is None


def test_peg_larger_than_hole_does_not_insert(make_env):
    env = make_env(clearance=-0.001)  # hole 1 mm narrower than the peg
    env.reset(seed=0)
    drop_leg(env, (0, 0, 0), clearance_ok=False)
    depth, _ = tip_depth(env)
    assert depth < 0.0035  # only the rounded tip dips into the narrower hole (2.8 mm for a 4.5 mm hole)
    assert env.unwrapped.fastened_into(LEG) is None


def test_leg_must_be_turned_to_fasten(make_env):
    env = make_env()
    env.reset(seed=0)
    a = drop_leg(env, (0, 0, 0))
    u = env.unwrapped
    leg_body = u.model.body(LEG).id
    u.data.xfrc_applied[leg_body] = [0, 0, -5.0, 0, 0, 0]  # pushing down without turning: stays at the thread start
    for _ in range(10):
        env.step(a)
    assert tip_depth(env)[0] == pytest.approx(0.006, abs=0.001)
    assert u.screw_progress("square_table_top_nut0") < 0.05
    u.data.xfrc_applied[leg_body] = [0, 0, -1.0, 0, 0, -0.15]  # turning clockwise (from above) screws it in
    for _ in range(40):
        _, _, terminated, _, info = env.step(a)
        if terminated:
            break
    assert u.screw_progress("square_table_top_nut0") > 0.95
    assert tip_depth(env)[0] == pytest.approx(st.HOLE_DEPTH, abs=0.0015)
    assert info["is_success"] and terminated


@pytest.mark.parametrize("seed", [0, 1])
def test_expert_assembles_one_leg(make_env, seed):
    env = make_env()
    result = run_episode(env, make_expert("one_leg"), seed)
    assert result["success"], result
    assert result["bottlenecks"] == 1
    assert result["steps"] < env.unwrapped._max_episode_steps


def test_expert_noise_varies_demonstrations(make_env):
    env = make_env()
    a = expert_actions(env, 5, 80)
    b = expert_actions(env, 5, 80)
    np.testing.assert_array_equal(np.array(a), np.array(b))  # same seed: same demonstration
    expert = make_expert("one_leg", noise=1.0)
    env.reset(seed=5)
    expert.reset(env, np.random.default_rng(1234))  # another draw of the variations for the same scene
    c = []
    for _ in range(80):
        c.append(expert.act())
        env.step(c[-1])
    assert np.abs(np.array(a) - np.array(c)).max() > 0.002


def test_observation_is_a_function_of_the_saved_state(make_env):
    env = make_env(obs_type="pixels_state", image_height=48, image_width=64)
    env.reset(seed=2)
    actions = expert_actions(env, 2, 30)
    obs = env.unwrapped.observation()
    u = env.unwrapped
    u.set_state(u.get_state())
    again = u.observation()
    np.testing.assert_array_equal(obs["agent_pos"], again["agent_pos"])
    np.testing.assert_array_equal(obs["environment_state"], again["environment_state"])
    np.testing.assert_array_equal(obs["pixels"]["front"], again["pixels"]["front"])
    assert len(actions) == 30
