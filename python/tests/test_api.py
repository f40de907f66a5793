"""Conformance of ``batchsim.VectorEnv`` and ``batchsim.MergeEnv`` to
gymnasium's API: spaces, dtypes, shapes, same-step autoreset with
``final_obs`` / ``final_info``, ``check_env``, registration, seeding, thread
count, and the views that steps overwrite without allocating."""

from __future__ import annotations

import copy
import tracemalloc
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import batchsim

APPROACHES = [("co-opt", 12, 2), ("seq-power", 11, 1), ("seq-accel", 11, 1)]


def random_actions(rng, n, ad):
    return rng.uniform(-1.0, 1.0, size=(n, ad)).astype(np.float32)


@pytest.mark.parametrize("approach,od,ad", APPROACHES)
def test_spaces_dtypes_and_shapes(approach, od, ad):
    env = batchsim.VectorEnv(num_envs=7, approach=approach, seed=1)
    assert isinstance(env, gym.vector.VectorEnv)
    assert env.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    so, sa = env.single_observation_space, env.single_action_space
    assert isinstance(so, gym.spaces.Box) and isinstance(sa, gym.spaces.Box)
    assert so.shape == (od,) and sa.shape == (ad,)
    assert so.dtype == np.float32 and sa.dtype == np.float32
    assert np.all(sa.low == -1.0) and np.all(sa.high == 1.0)
    assert env.observation_space.shape == (7, od) and env.action_space.shape == (7, ad)
    assert env.observation_space.dtype == np.float32 and env.action_space.dtype == np.float32
    obs, infos = env.reset(seed=3)
    assert infos == {}
    assert obs.shape == (7, od) and obs.dtype == np.float32
    assert obs in env.observation_space
    # A new episode starts at d = start_d = −100 m (d/200) with a = 0.
    assert np.all(obs[:, 4] == np.float32(-0.5)) and np.all(obs[:, 6] == 0.0)
    out = env.step(np.zeros((7, ad), dtype=np.float64))
    o, r, te, tr, info = out
    assert o.shape == (7, od) and o.dtype == np.float32
    assert r.shape == (7,) and r.dtype == np.float32
    assert te.shape == (7,) and te.dtype == np.bool_
    assert tr.shape == (7,) and tr.dtype == np.bool_
    assert isinstance(info, dict)
    env.close()


def run_until_episodes(env, k, rng):
    """Step with random actions until ≥ k episodes ended; every step's copy."""
    steps = []
    ended = 0
    while ended < k:
        a = random_actions(rng, env.num_envs, env.act_dim)
        obs, r, te, tr, infos = env.step(a)
        # infos' arrays are views too (overwritten by the next step).
        steps.append((a, obs.copy(), r.copy(), te.copy(), tr.copy(), copy.deepcopy(infos)))
        ended += int((te | tr).sum())
    return steps


def test_same_step_autoreset_final_obs_and_final_info():
    env = batchsim.VectorEnv(num_envs=16, seed=5)
    env.reset(seed=5)
    rng = np.random.default_rng(0)
    steps = run_until_episodes(env, 40, rng)
    seen = 0
    for a, obs, r, te, tr, infos in steps:
        done = te | tr
        assert not np.any(te & tr)
        if not done.any():
            assert infos == {}
            continue
        for key in ("final_obs", "_final_obs", "final_info", "_final_info"):
            assert key in infos
        assert np.array_equal(infos["_final_obs"], done)
        assert np.array_equal(infos["_final_info"], done)
        fo, fi = infos["final_obs"], infos["final_info"]
        assert fo.dtype == object and fo.shape == (16,)
        for i in range(16):
            if not done[i]:
                assert fo[i] is None
                assert fi["return"][i] == 0 and not fi["collision"][i]
                continue
            seen += 1
            last = fo[i]
            assert last.shape == (12,) and last.dtype == np.float32
            # The returned row is already the next episode's first observation.
            assert obs[i, 4] == np.float32(-0.5) and obs[i, 6] == 0.0
            assert not np.array_equal(last, obs[i])
            outcomes = [bool(fi[k][i]) for k in ("collision", "stop", "success", "truncated")]
            assert sum(outcomes) == 1
            assert bool(fi["truncated"][i]) == bool(tr[i])
            assert fi["_return"][i] and fi["_collision"][i]
            assert fi["length"][i] >= 1 and fi["length"].dtype == np.int64
            assert fi["return"].dtype == np.float64 and fi["collision"].dtype == np.bool_
            if fi["success"][i]:
                assert last[4] >= np.float32(0.5)  # d ≥ success_d = 100 m
            if fi["stop"][i]:
                assert last[5] == 0.0  # v = 0
            c = fi["cost_fuel_usd"][i] + fi["cost_electricity_usd"][i]
            assert fi["cost_combined_usd"][i] == pytest.approx(c, abs=1e-15)
            terms = sum(fi[k][i] for k in ("r_merge", "r_braking", "r_gap", "r_jerk", "r_energy", "r_terminal"))
            assert fi["return"][i] == pytest.approx(terms, rel=1e-9, abs=1e-9)
    assert seen >= 40


def test_episode_keys_are_the_documented_statistics_with_their_dtypes():
    keys = batchsim.EPISODE_KEYS
    assert isinstance(keys, tuple) and len(keys) == len(set(keys)) == 24
    ints = {"length", "saturated_steps"}
    flags = {"collision", "stop", "success", "truncated", "saturated", "merge_behind", "merge_ahead_p1", "reached_merge"}
    env = batchsim.VectorEnv(num_envs=8, seed=3)
    env.reset(seed=3)
    steps = run_until_episodes(env, 8, np.random.default_rng(3))
    fi = next(infos["final_info"] for *_, infos in steps if infos)
    assert {k for k in fi if not k.startswith("_")} == set(keys)
    for k in keys:
        want = np.int64 if k in ints else np.bool_ if k in flags else np.float64
        assert fi[k].dtype == want, k
    for *_, infos in steps:
        if infos:
            m, fi = infos["_final_info"], infos["final_info"]
            assert np.array_equal(fi["saturated"][m], fi["saturated_steps"][m] > 0)
    doc = (Path(__file__).parents[2] / "docs" / "PYTHON.md").read_text()
    assert [k for k in keys if f"`{k}`" not in doc] == []


def test_episode_return_is_the_sum_of_step_rewards_and_length_counts_steps():
    n = 8
    env = batchsim.VectorEnv(num_envs=n, seed=2, threads=1)
    env.reset(seed=2)
    rng = np.random.default_rng(1)
    acc = np.zeros(n)
    length = np.zeros(n, dtype=int)
    checked = 0
    for _ in range(400):
        obs, r, te, tr, infos = env.step(random_actions(rng, n, 2))
        acc += r
        length += 1
        for i in np.flatnonzero(te | tr):
            fi = infos["final_info"]
            # rewards are float32 per step, the return an f64 sum
            assert fi["return"][i] == pytest.approx(acc[i], abs=1e-4 * length[i])
            assert fi["length"][i] == length[i]
            acc[i], length[i] = 0.0, 0
            checked += 1
    assert checked > 10


def test_truncation_at_the_time_limit():
    # A 2 s limit: every episode that does not end first truncates on its 20th step.
    env = batchsim.VectorEnv(num_envs=4, seed=0, overrides={"run.episode_s": 2.0})
    assert env.max_episode_steps == 20
    env.reset(seed=0)
    a = np.zeros((4, 2), dtype=np.float32)
    a[:, 0] = 0.2  # some engine power, regeneration off: keep rolling
    a[:, 1] = 0.7
    for t in range(1, 21):
        obs, r, te, tr, infos = env.step(a)
        if t < 20:
            assert not tr.any()
    assert tr.all() and not te.any()
    fi = infos["final_info"]
    assert fi["truncated"].all() and (fi["length"] == 20).all()


def test_vector_env_equals_gymnasium_sync_vector_env_of_the_single_env():
    """num_envs=1 through the engine's autoreset equals gymnasium's own
    SyncVectorEnv in SAME_STEP mode over MergeEnv: observations, rewards,
    flags and every info key and mask."""
    seed = 11
    native = batchsim.VectorEnv(num_envs=1, seed=seed)
    sync = gym.vector.SyncVectorEnv([lambda: batchsim.MergeEnv()], autoreset_mode=AutoresetMode.SAME_STEP)
    o1, i1 = native.reset(seed=seed)
    o2, i2 = sync.reset(seed=seed)
    assert np.array_equal(o1, o2) and i1 == i2 == {}
    rng = np.random.default_rng(4)
    ends = 0
    for _ in range(800):
        a = random_actions(rng, 1, 2)
        n_out = native.step(a)
        s_out = sync.step(a)
        for x, y in zip(n_out[:4], s_out[:4]):
            assert np.array_equal(x, y)
        assert n_out[1].dtype == np.float32
        ni, si = n_out[4], s_out[4]
        assert sorted(ni) == sorted(si)
        if ni:
            ends += 1
            assert np.array_equal(ni["final_obs"][0], si["final_obs"][0])
            assert np.array_equal(ni["_final_obs"], si["_final_obs"])
            assert np.array_equal(ni["_final_info"], si["_final_info"])
            assert sorted(ni["final_info"]) == sorted(si["final_info"])
            for k, v in si["final_info"].items():
                assert ni["final_info"][k].dtype == v.dtype, k
                assert np.array_equal(ni["final_info"][k], v), k
    assert ends >= 3


@pytest.mark.parametrize("approach", [a for a, _, _ in APPROACHES])
def test_check_env_passes_on_the_single_env(approach):
    from gymnasium.utils.env_checker import check_env

    env = gym.make("batchsim/Merge-v0", approach=approach)
    assert isinstance(env.unwrapped, batchsim.MergeEnv)
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape


def test_make_vec_gives_the_native_vector_env():
    env = gym.make_vec("batchsim/Merge-v0", num_envs=5, vectorization_mode="vector_entry_point", approach="seq-accel")
    assert isinstance(env, batchsim.VectorEnv)
    assert env.num_envs == 5 and env.single_action_space.shape == (1,)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (5, 11)
    env.close()


def trajectory(env, seed, steps=150, reset=True):
    if reset:
        obs, _ = env.reset(seed=seed)
    else:
        obs, _ = env.reset()
    rng = np.random.default_rng(99)
    out = [obs.copy()]
    for _ in range(steps):
        o, r, te, tr, infos = env.step(random_actions(rng, env.num_envs, env.act_dim))
        out += [o.copy(), r.copy(), te.copy(), tr.copy()]
        if infos:
            out.append(infos["final_info"]["return"].copy())
    return out


def same(a, b):
    return len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))


def test_seeding():
    env = batchsim.VectorEnv(num_envs=6)
    a = trajectory(env, 3)
    b = trajectory(env, 3)
    c = trajectory(env, 4)
    assert same(a, b)
    assert not same(a, c)
    # The constructor's seed is the first reset's.
    assert same(trajectory(batchsim.VectorEnv(num_envs=6, seed=3), None, reset=False), a)
    # reset() after stepping restarts from a seed drawn from np_random:
    # deterministic given the last seed, and new episodes.
    env.reset(seed=3)
    env.step(np.zeros((6, 2), np.float32))
    d = trajectory(env, None, reset=False)
    env.reset(seed=3)
    env.step(np.zeros((6, 2), np.float32))
    e = trajectory(env, None, reset=False)
    assert same(d, e) and not same(d, a)


def test_single_env_is_env_0_of_the_vector_env():
    vec = batchsim.VectorEnv(num_envs=5, seed=8)
    single = batchsim.MergeEnv(seed=8)
    vo, _ = vec.reset(seed=8)
    so, _ = single.reset(seed=8)
    assert np.array_equal(vo[0], so)
    rng = np.random.default_rng(2)
    episodes = 0
    for _ in range(500):
        a = random_actions(rng, 5, 2)
        vo, vr, vte, vtr, vinfo = vec.step(a)
        so, sr, ste, str_, sinfo = single.step(a[0])
        assert vr[0] == np.float32(sr) and vte[0] == ste and vtr[0] == str_
        if ste or str_:
            episodes += 1
            assert np.array_equal(vinfo["final_obs"][0], so)
            for k in batchsim.EPISODE_KEYS:
                assert vinfo["final_info"][k][0] == sinfo[k], k
            so, _ = single.reset()
        assert np.array_equal(vo[0], so)
    assert episodes >= 3


def test_results_do_not_depend_on_the_thread_count():
    runs = []
    for threads in (1, 2):
        env = batchsim.VectorEnv(num_envs=100, seed=6, threads=threads)
        assert env.threads == threads
        runs.append(trajectory(env, 6, steps=200))
    assert same(*runs)


def test_step_returns_views_and_allocates_no_observation_block():
    n = 2048
    env = batchsim.VectorEnv(num_envs=n, seed=0)
    obs0, _ = env.reset(seed=0)
    a = np.zeros((n, 2), dtype=np.float32)
    a[:, 1] = 0.7
    out = env.step(a)
    ptr = obs0.__array_interface__["data"][0]
    block = obs0.nbytes  # 2048 × 12 × 4 = 96 KiB
    tracemalloc.start()
    snap0 = tracemalloc.take_snapshot()
    peak_before = tracemalloc.get_traced_memory()[1]
    for _ in range(50):
        o, r, te, tr, infos = env.step(a)
        assert o is obs0 and o.__array_interface__["data"][0] == ptr
        assert r is out[1] and te is out[2] and tr is out[3]
    cur, peak = tracemalloc.get_traced_memory()
    snap1 = tracemalloc.take_snapshot()
    tracemalloc.stop()
    # No allocation as large as the observation block was made (numpy
    # reports its buffers to tracemalloc), and nothing grew.
    assert peak - 0 < block, f"peak traced {peak} B ≥ one observation block {block} B"
    grown = sum(s.size_diff for s in snap1.compare_to(snap0, "filename") if s.size_diff > 0)
    assert grown < block // 4, grown
    del peak_before, cur
    # reset keeps the same buffer too.
    o2, _ = env.reset(seed=1)
    assert o2 is obs0
    # The view is overwritten by the next step; copy=True returns fresh arrays.
    before = obs0.copy()
    env.step(a)
    assert not np.array_equal(before, obs0)
    cenv = batchsim.VectorEnv(num_envs=4, seed=0, copy=True)
    c1, _ = cenv.reset(seed=0)
    c2 = cenv.step(np.zeros((4, 2), np.float32))[0]
    c3 = cenv.step(np.zeros((4, 2), np.float32))[0]
    assert c1 is not c2 and c2 is not c3 and not np.shares_memory(c2, c3)


def test_tracemalloc_sees_numpy_buffers():
    """The allocation test above can fail: numpy's buffers are traced."""
    tracemalloc.start()
    x = np.empty((2048, 12), np.float32)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak >= x.nbytes


def test_gymnasium_record_episode_statistics_agrees_with_final_info():
    from gymnasium.wrappers.vector import ClipAction, RecordEpisodeStatistics

    env = ClipAction(RecordEpisodeStatistics(batchsim.VectorEnv(num_envs=8, seed=0)))
    env.reset(seed=0)
    env.action_space.seed(0)
    seen = 0
    for _ in range(400):
        _, _, _, _, info = env.step(env.action_space.sample())
        if "episode" in info:
            m = info["_episode"]
            assert np.array_equal(m, info["_final_info"])
            assert np.allclose(info["episode"]["r"][m], info["final_info"]["return"][m], atol=1e-3)
            assert np.array_equal(info["episode"]["l"][m], info["final_info"]["length"][m])
            seen += int(m.sum())
    assert seen > 10
