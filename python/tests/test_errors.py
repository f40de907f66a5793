"""Every bad input raises ``ValueError`` (``FileNotFoundError`` for a
missing file) naming what is wrong; none crashes the interpreter; a bad
action leaves the environment as it was."""

from __future__ import annotations

import numpy as np
import pytest

import batchsim

N = 4


@pytest.fixture
def env():
    e = batchsim.VectorEnv(num_envs=N, seed=0)
    e.reset(seed=0)
    return e


@pytest.mark.parametrize(
    "actions,match",
    [
        (np.zeros((N, 3), np.float32), r"expected shape \(4, 2\), got \(4, 3\)"),
        (np.zeros((N + 1, 2), np.float32), r"expected shape \(4, 2\), got \(5, 2\)"),
        (np.zeros(N * 2, np.float32), r"expected shape \(4, 2\), got \(8,\)"),
        (np.zeros((N, 2, 1), np.float32), r"expected shape \(4, 2\), got \(4, 2, 1\)"),
        (np.zeros((N, 2), np.int64), r"dtype int64 is not float32 or float64"),
        (np.zeros((N, 2), np.float16), r"dtype float16 is not float32 or float64"),
        (np.zeros((N, 2), np.complex64), r"dtype complex64 is not float32 or float64"),
        (np.zeros((N, 2), object), r"dtype object is not float32 or float64"),
        ([[0.0, 0.0]] * N, r"expected a numpy array of shape \(4, 2\) and dtype float32 or float64, got list"),
        (None, r"got NoneType"),
        (0.5, r"got float"),
    ],
)
def test_bad_action_arrays(env, actions, match):
    with pytest.raises(ValueError, match=match):
        env.step(actions)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_non_finite_actions_name_env_and_index(env, bad, dtype):
    obs = env.reset(seed=0)[0].copy()
    a = np.zeros((N, 2), dtype)
    a[2, 1] = bad
    with pytest.raises(ValueError, match=r"actions: non-finite value .* for env 2 \(index 5\)"):
        env.step(a)
    # Nothing was stepped: the next good step is the first step of seed 0.
    assert np.array_equal(env._obs, obs)
    ref = batchsim.VectorEnv(num_envs=N, seed=0)
    good = np.zeros((N, 2), np.float32)
    assert np.array_equal(env.step(good)[0], ref.step(good)[0])


def test_strided_and_out_of_range_actions_are_accepted(env):
    a = np.zeros((N, 4), np.float64)[:, ::2]  # not contiguous
    assert not a.flags["C_CONTIGUOUS"]
    env.step(a)
    env.step(np.full((N, 2), 7.0, np.float32))  # clipped to [−1, 1] by the engine
    ref = batchsim.VectorEnv(num_envs=N, seed=0)
    ref.step(np.zeros((N, 2), np.float32))
    ref.step(np.full((N, 2), 1.0, np.float32))
    assert np.array_equal(env._obs, ref._obs)


@pytest.mark.parametrize(
    "kwargs,exc,match",
    [
        ({"num_envs": 0}, ValueError, r"invalid value for `num_envs`: 0 \(allowed: an integer ≥ 1\)"),
        ({"num_envs": -3}, ValueError, r"num_envs"),
        ({"num_envs": 2.5}, ValueError, r"num_envs"),
        ({"seed": -1}, ValueError, r"invalid value for `seed`: -1"),
        ({"seed": 2**64}, ValueError, r"seed"),
        ({"threads": -1}, ValueError, r"threads"),
        ({"approach": "co-optt"}, ValueError,
         r"invalid value for `approach`: co-optt \(allowed: one of co-opt, seq-power, seq-accel\)"),
        ({"overrides": {"phev.mass": -3}}, ValueError, r"invalid value for `phev.mass`: -3 \(allowed: > 0\)"),
        ({"overrides": {"run.dt": 0}}, ValueError, r"run.dt"),
        ({"overrides": {"nosuch.key": 1}}, ValueError, r"nosuch"),
        ({"overrides": {"phev": 1}}, ValueError, r"the key must be section.key"),
        ({"overrides": {"phev.mass": object()}}, ValueError, r"not a TOML value"),
        ({"overrides": "phev.mass=3"}, ValueError, r"got one string"),
        ({"overrides": 3}, ValueError, r"overrides: expected a dict"),
        ({"overrides": ["phev.mass"]}, ValueError, r"expected section.key=value"),
        ({"config": {"phev": {"masss": 1500.0}}}, ValueError, r"config dict: .*masss"),
        ({"config": {"run": 3}}, ValueError, r"config dict"),
        ({"config": 3}, ValueError, r"config: expected a TOML file path or a dict"),
        ({"config": "/no/such/config.toml"}, FileNotFoundError, r"/no/such/config.toml"),
        ({"render_mode": "human"}, ValueError, r"render_mode"),
    ],
)
def test_bad_constructor_arguments(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        batchsim.VectorEnv(**{"num_envs": 2, **kwargs})


def test_bad_config_file_names_the_file(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[reward]\nw_c = \n")
    with pytest.raises(ValueError, match=str(p)):
        batchsim.VectorEnv(num_envs=2, config=p)
    p.write_text("[reward]\nw_cc = 0.1\n")
    with pytest.raises(ValueError, match=r"w_cc"):
        batchsim.VectorEnv(num_envs=2, config=str(p))


def test_bad_reset_arguments(env):
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=-5)
    with pytest.raises(ValueError, match="options"):
        env.reset(options={"x": 1})


def test_single_env_bad_actions():
    e = batchsim.MergeEnv(approach="seq-accel")
    e.reset(seed=0)
    for a, match in [
        (np.zeros(2, np.float32), r"expected shape \(1,\)"),
        (np.zeros((1, 1), np.float32), r"expected shape \(1,\)"),
        (np.zeros(1, np.int32), r"dtype int32"),
        (np.array([np.nan], np.float32), r"non-finite"),
        ([0.0], r"got list"),
    ]:
        with pytest.raises(ValueError, match=match):
            e.step(a)


def test_policy_bad_inputs(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such checkpoint"):
        batchsim.Policy.load(tmp_path / "nothing")
    bogus = tmp_path / "bogus.safetensors"
    bogus.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="bogus.safetensors"):
        batchsim.Policy.load(bogus)
    with pytest.raises(ValueError, match=r"invalid value for `policy`: nope"):
        batchsim.Policy.builtin("nope")
    p = batchsim.Policy.builtin("constant:0")
    with pytest.raises(ValueError, match=r"obs: expected shape \(12,\), got \(11,\)"):
        p.act(np.zeros(11, np.float32))
    with pytest.raises(ValueError, match=r"obs: expected shape \(3, 12\), got \(3, 11\)"):
        p.act(np.zeros((3, 11), np.float32))
    with pytest.raises(ValueError, match=r"dtype int64"):
        p.act(np.zeros(12, np.int64))
    x = np.zeros((3, 12), np.float32)
    x[1, 4] = np.nan
    with pytest.raises(ValueError, match=r"obs: non-finite value NaN in row 1 \(index 16\)"):
        p.act(x)
    with pytest.raises(ValueError, match=r"got list"):
        p.act([0.0] * 12)
