"""Every bad input raises ``ValueError`` (``FileNotFoundError`` for a
missing file) naming what is wrong; none crashes the interpreter; a bad
action leaves the environment as it was."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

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
        ({"num_envs": 0}, ValueError, r"invalid value for `num_envs`: 0 \(allowed: an integer in \[1, 10000000\]\)"),
        ({"num_envs": -3}, ValueError, r"num_envs"),
        ({"num_envs": 2.5}, ValueError, r"num_envs"),
        ({"num_envs": "4"}, ValueError, r"invalid value for `num_envs`: '4'"),
        ({"seed": -1}, ValueError, r"invalid value for `seed`: -1"),
        ({"seed": 2**64}, ValueError, r"seed"),
        ({"threads": -1}, ValueError, r"threads"),
        ({"threads": 2**63}, ValueError, r"invalid value for `threads`: 9223372036854775808 \(allowed: an integer in \[0, 1024\]\)"),
        ({"threads": 4097}, ValueError, r"`threads`: 4097 \(allowed"),
        ({"threads": 1.0}, ValueError, r"`threads`: 1.0 \(allowed"),
        ({"approach": 5}, ValueError,
         r"invalid value for `approach`: 5 \(allowed: one of co-opt, seq-power, seq-accel \(a str\), or None\)"),
        ({"copy": "no"}, ValueError, r"invalid value for `copy`: 'no' \(allowed: True or False\)"),
        ({"copy": 1}, ValueError, r"`copy`: 1"),
        ({"overrides": {"reward.w_gap": np.array([0.5])}}, ValueError,
         r"overrides: `reward.w_gap`: a numpy array of shape \(1,\) is not a TOML value \(allowed: a scalar"),
        ({"config": {"reward": {"w_gap": np.zeros((2, 2))}}}, ValueError,
         r"config: `reward.w_gap`: a numpy array of shape \(2, 2\)"),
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
        (np.zeros(1, np.int32), r"^action: dtype int32 is not float32 or float64$"),
        (np.array([np.nan], np.float32), r"^action: non-finite value NaN \(index 0\)$"),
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
    with pytest.raises(ValueError, match=r"obs: expected shape \(12,\) or \(n, 12\), got \(2, 3, 12\)"):
        p.act(np.zeros((2, 3, 12), np.float32))
    with pytest.raises(ValueError, match=r"invalid value for `name`: 123 \(allowed: constant:A .*\(a str\)\)"):
        batchsim.Policy.builtin(123)
    with pytest.raises(ValueError, match=r"dtype int64"):
        p.act(np.zeros(12, np.int64))
    x = np.zeros((3, 12), np.float32)
    x[1, 4] = np.nan
    with pytest.raises(ValueError, match=r"obs: non-finite value NaN in row 1 \(index 16\)"):
        p.act(x)
    with pytest.raises(ValueError, match=r"got list"):
        p.act([0.0] * 12)


def test_numpy_scalars_are_config_values():
    toml = batchsim.config_toml(
        overrides={
            "reward.w_gap": np.float64(0.25),
            "reward.w_j": np.float32(0.5),
            "sac.buffer_size": np.int64(5000),
            "sac.batch_norm": np.bool_(True),
            "reward.w_b": np.array(0.125),  # 0-d: a scalar
        }
    )
    lines = set(toml.splitlines())
    for line in ("w_gap = 0.25", "w_j = 0.5", "buffer_size = 5000", "batch_norm = true", "w_b = 0.125"):
        assert line in lines, (line, toml)
    assert batchsim.VectorEnv(num_envs=np.int64(3), threads=np.int32(1)).num_envs == 3


def run_python(code: str) -> subprocess.CompletedProcess:
    """``code`` in a fresh interpreter with at most 4 GiB of address space
    (a crash or an allocation failure there fails the test, not the test
    run)."""

    def limit():
        import resource

        resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))

    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=120, preexec_fn=limit
    )


@pytest.mark.parametrize(
    "num_envs,match",
    [
        # The config's run.envs limit, before anything is allocated (these
        # overflowed, panicked or aborted on allocation).
        ("10**7 + 1", r"invalid value for `num_envs`: 10000001 \(allowed: an integer in \[1, 10000000\]\)"),
        ("10**9", r"`num_envs`: 1000000000 \(allowed"),
        ("2**62", r"`num_envs`: 4611686018427387904 \(allowed"),
        ("2**63", r"`num_envs`: 9223372036854775808 \(allowed"),
        ("2**64", r"`num_envs`: 18446744073709551616 \(allowed"),
        # Within the limit but not in memory: the library's estimate
        # (pipeline::memory::envs) against the memory available, as
        # `batchsim eval --envs` refuses it (≈ 73 GB here).
        ("10**7", r"not enough memory: .*10000000 environments \(num_envs"),
    ],
)
def test_sizes_beyond_the_limit_or_the_memory_are_refused_before_allocating(num_envs, match):
    if num_envs == "10**7":
        if os.environ.get("BATCHSIM_NO_MEM_CHECK") == "1":
            pytest.skip("BATCHSIM_NO_MEM_CHECK=1 turns the check off")
        meminfo = Path("/proc/meminfo")
        if not meminfo.is_file():
            pytest.skip("the memory check reads /proc/meminfo (Linux)")
        kb = next(int(x.split()[1]) for x in meminfo.read_text().splitlines() if x.startswith("MemAvailable:"))
        if kb * 1024 > 50e9:
            pytest.skip("this machine might fit 10^7 environments")
    p = run_python(
        f"""
        import batchsim
        try:
            batchsim.VectorEnv(num_envs={num_envs})
        except ValueError as e:
            print("ValueError:", e)
        """
    )
    assert p.returncode == 0, (p.returncode, p.stderr[-2000:])
    assert p.stdout.startswith("ValueError: ") and re.search(match, p.stdout), p.stdout


@pytest.mark.parametrize(
    "setup,kwargs,match",
    [
        ('d = {}; d["reward"] = d', "config=d", r"config: `reward(\.reward)+`: nested more than 16 levels"),
        ("l = []; l.append(l)", 'config={"reward": {"w_gap": l}}', r"config: `reward.w_gap`: nested more than 16"),
        ("l = []; l.append(l)", 'overrides={"reward.w_gap": l}', r"overrides: `reward.w_gap`: nested more than 16"),
    ],
)
def test_self_containing_config_is_refused(setup, kwargs, match):
    p = run_python(
        f"""
        import batchsim
        {setup}
        try:
            batchsim.VectorEnv(num_envs=2, {kwargs})
        except ValueError as e:
            print("ValueError:", e)
        """
    )
    assert p.returncode == 0, (p.returncode, p.stderr[-2000:])
    assert p.stdout.startswith("ValueError: "), p.stdout
    assert re.search(match, p.stdout), p.stdout


@pytest.mark.parametrize("big,clip", [(1e300, 1.0), (-1e39, -1.0), (3.5e38, 1.0), (np.finfo(np.float64).max, 1.0)])
def test_huge_finite_float64_actions_are_clipped(big, clip):
    env = batchsim.VectorEnv(num_envs=N, seed=0)
    ref = batchsim.VectorEnv(num_envs=N, seed=0)
    a = np.zeros((N, 2), np.float64)
    a[1, 0] = big
    b = np.zeros((N, 2), np.float32)
    b[1, 0] = clip
    assert np.array_equal(env.step(a)[0], ref.step(b)[0])
    single = batchsim.MergeEnv(seed=0)
    single_ref = batchsim.MergeEnv(seed=0)
    single.reset(seed=0), single_ref.reset(seed=0)
    assert np.array_equal(single.step(np.array([big, 0.0]))[0], single_ref.step(np.array([clip, 0.0], np.float32))[0])


def test_policy_refuses_observations_beyond_float32():
    p = batchsim.Policy.builtin("idm")
    x = np.zeros((3, 12), np.float64)
    x[2, 5] = 1e300
    with pytest.raises(ValueError, match=r"obs: value 1e300 in row 2 \(index 29\) is outside the float32 range"):
        p.act(x)
    with pytest.raises(ValueError, match=r"obs: value -1e39 in row 0 \(index 3\)"):
        p.act(np.array([0, 0, 0, -1e39] + [0] * 8, np.float64))
    with pytest.raises(ValueError, match=r"obs: non-finite value inf in row 0"):
        p.act(np.array([np.inf] + [0] * 11, np.float64))
    # float64 inside the range: as float32.
    y = np.random.default_rng(0).uniform(-1, 1, (5, 12))
    assert np.array_equal(p.act(y), p.act(y.astype(np.float32)))


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"seed": -1}, r"invalid value for `seed`: -1 \(allowed: an integer in \[0, 2\^64\)\)"),
        ({"seed": 2**64}, r"invalid value for `seed`: 18446744073709551616 \(allowed"),
        ({"seed": 1.5}, r"invalid value for `seed`: 1.5 \(allowed"),
        ({"seed": True}, r"invalid value for `seed`: True \(allowed"),
        ({"approach": 5}, r"invalid value for `approach`: 5 \(allowed: one of co-opt"),
        ({"overrides": {"reward.w_gap": np.array([0.5, 1.0])}}, r"overrides: `reward.w_gap`: a numpy array"),
    ],
)
def test_policy_builtin_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        batchsim.Policy.builtin("random", **kwargs)


def _masked(shape, dtype=np.float32):
    """A masked array of `shape` with its first entry masked."""
    m = np.zeros(shape, bool)
    m.flat[0] = True
    return np.ma.masked_array(np.full(shape, 0.5, dtype), mask=m)


MASKED = r"a numpy masked array is not supported \(its mask would be ignored; pass a plain array, e\.g\. x\.filled\(value\)\)"


def test_masked_arrays_are_refused_not_read_as_plain_arrays(env):
    """A masked array's mask would be ignored (its data read as it is), so
    every array argument refuses one, masked entries or not, and nothing is
    stepped."""
    obs = env._obs.copy()
    for a in (_masked((N, 2)), _masked((N, 2), np.float64), np.ma.masked_array(np.zeros((N, 2), np.float32))):
        with pytest.raises(ValueError, match=r"^actions: " + MASKED):
            env.step(a)
    assert np.array_equal(env._obs, obs)
    single = batchsim.MergeEnv(seed=0)
    single.reset(seed=0)
    with pytest.raises(ValueError, match=r"^action: " + MASKED):
        single.step(_masked(2))
    p = batchsim.Policy.builtin("idm")
    for x in (_masked(12), _masked((3, 12)), np.ma.masked_array(np.zeros((3, 12)))):
        with pytest.raises(ValueError, match=r"^obs: " + MASKED):
            p.act(x)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"overrides": {"reward.w_gap": np.ma.masked}}, r"overrides: `reward.w_gap`: a numpy masked array is not a "
         r"TOML value \(its mask would be ignored; allowed: a scalar"),
        ({"overrides": {"reward.w_gap": np.ma.masked_array(0.7, mask=False)}}, r"overrides: `reward.w_gap`: a numpy masked"),
        ({"config": {"reward": {"w_gap": np.ma.masked_array([0.7])}}}, r"config: `reward.w_gap`: a numpy masked"),
        ({"seed": np.ma.masked_array(3, mask=True)},
         r"invalid value for `seed`: a numpy masked array \(allowed: an integer in \[0, 2\^64\)\)"),
        ({"num_envs": np.ma.masked_array(3)}, r"invalid value for `num_envs`: a numpy masked array \(allowed"),
        ({"threads": np.ma.masked_array(1)}, r"invalid value for `threads`: a numpy masked array \(allowed"),
        ({"max_episode_steps": np.ma.masked}, r"max_episode_steps: masked \(allowed: 300, set by"),
        ({"max_episode_steps": np.array([300, 300])}, r"max_episode_steps: array\(\[300, 300\]\) \(allowed: 300"),
    ],
)
def test_masked_and_array_arguments_are_refused(kwargs, match):
    """A masked value (``np.ma.masked`` too) is refused wherever a scalar
    is taken, rather than read with its mask ignored; so is an array as
    ``max_episode_steps``."""
    with pytest.raises(ValueError, match=match):
        batchsim.VectorEnv(**{"num_envs": 2, **kwargs})
    if "num_envs" not in kwargs and "threads" not in kwargs:
        with pytest.raises(ValueError, match=match):
            batchsim.MergeEnv(**kwargs)


def test_masked_seed_is_refused_by_reset(env):
    with pytest.raises(ValueError, match=r"invalid value for `seed`: a numpy masked array"):
        env.reset(seed=np.ma.masked_array(3, mask=True))


def _unaligned(x: np.ndarray) -> np.ndarray:
    """`x`'s values in an array whose data is one byte off its alignment."""
    buf = np.zeros(x.nbytes + 1, np.uint8)[1:]
    u = np.ndarray(x.shape, x.dtype, buffer=buf.data)
    u[...] = x
    assert not u.flags.aligned
    return u


def test_unaligned_and_byte_swapped_arrays(env):
    """An unaligned array is read as its aligned copy (rust-numpy's views
    need aligned data); one in non-native byte order is refused saying so."""
    ref = batchsim.VectorEnv(num_envs=N, seed=0)
    a = np.random.default_rng(0).uniform(-1, 1, (N, 2)).astype(np.float32)
    assert np.array_equal(env.step(_unaligned(a))[0], ref.step(a)[0])
    swapped = a.astype(a.dtype.newbyteorder())
    with pytest.raises(ValueError, match=rf"actions: dtype {re.escape(swapped.dtype.str)} is float32 in non-native "
                       r"byte order \(allowed: native byte order; convert with x.astype\(np.float32\)\)"):
        env.step(swapped)
    p = batchsim.Policy.builtin("idm")
    x = np.random.default_rng(1).uniform(-1, 1, (3, 12))
    assert np.array_equal(p.act(_unaligned(x)), p.act(x))
    with pytest.raises(ValueError, match=r"obs: dtype .f8 is float64 in non-native byte order"):
        p.act(x.astype(x.dtype.newbyteorder()))


@pytest.mark.parametrize("make", [lambda: batchsim.VectorEnv(num_envs=2), lambda: batchsim.MergeEnv()])
def test_envs_refuse_pickling_and_copying_by_name(make):
    """An env owns the engine's buffers and threads: pickle, copy and
    deepcopy say so (they raised a TypeError about a lock, or copy.copy
    shared the engine with the original)."""
    import copy
    import pickle

    env = make()
    name = type(env).__name__
    for f in (pickle.dumps, copy.copy, copy.deepcopy):
        with pytest.raises(TypeError, match=rf"batchsim\.{name} cannot be pickled or copied.*AsyncVectorEnv"):
            f(env)
    env.close()
