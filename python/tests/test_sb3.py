"""``batchsim.sb3.VecEnv``, the Stable-Baselines3 adapter: under SB3 where
it is installed, else under the stand-in of its ``VecEnv`` base class in
``sb3_stub/`` (CI installs no SB3); and ``batchsim.sb3`` without SB3."""

from __future__ import annotations

import importlib
import importlib.util
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import batchsim

STUB = Path(__file__).resolve().parent / "sb3_stub"


def _ours(name: str) -> bool:
    return name == "batchsim.sb3" or name.split(".")[0] == "stable_baselines3"


@pytest.fixture
def fresh_modules():
    """``batchsim.sb3`` and SB3 (or its stand-in) imported anew in the test
    and forgotten after it."""
    saved = {k: m for k, m in sys.modules.items() if _ours(k)}
    attr = vars(batchsim).pop("sb3", None)
    for k in saved:
        del sys.modules[k]
    yield
    for k in [k for k in sys.modules if _ours(k)]:
        del sys.modules[k]
    sys.modules.update(saved)
    vars(batchsim).pop("sb3", None)
    if attr is not None:
        batchsim.sb3 = attr


@pytest.fixture
def sb3(fresh_modules, monkeypatch):
    if importlib.util.find_spec("stable_baselines3") is None:
        monkeypatch.syspath_prepend(str(STUB))
    return importlib.import_module("batchsim.sb3")


def test_without_sb3_the_attribute_is_missing_and_the_import_says_what_to_install(fresh_modules, monkeypatch):
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)  # as if not installed
    assert getattr(batchsim, "sb3", None) is None
    assert not hasattr(batchsim, "sb3")
    with pytest.raises(AttributeError, match=r"pip install stable-baselines3"):
        batchsim.sb3  # noqa: B018
    with pytest.raises(ImportError, match=r"batchsim.sb3 needs Stable-Baselines3 .*pip install stable-baselines3"):
        importlib.import_module("batchsim.sb3")


def test_steps_with_sb3_infos(sb3):
    v = sb3.VecEnv(num_envs=2, seed=0)
    obs = v.reset()
    assert obs.shape == (2, 12) and obs.dtype == np.float32
    assert np.array_equal(obs, batchsim.VectorEnv(num_envs=2).reset(seed=0)[0])
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(400):
        obs, rewards, dones, infos = v.step(rng.uniform(-1, 1, (2, 2)).astype(np.float32))
        assert rewards.dtype == np.float32 and dones.dtype == np.bool_ and len(infos) == 2
        for e in np.flatnonzero(dones):
            ended += 1
            info = infos[e]
            assert info["terminal_observation"].shape == (12,)
            assert info["TimeLimit.truncated"] == info["truncated"]
            assert info["episode"]["r"] == info["return"] and info["episode"]["l"] == info["length"]
    assert ended > 0


@pytest.mark.parametrize("seed", [-1, 2**64, 1.5, True, "3"])
def test_seed_is_checked_as_the_native_env_checks_it(sb3, seed):
    v = sb3.VecEnv(num_envs=3, seed=0)
    with pytest.raises(ValueError, match=r"invalid value for `seed`"):
        v.seed(seed)
    # Nothing was taken: the next reset is seed 0's.
    assert np.array_equal(v.reset(), batchsim.VectorEnv(num_envs=3).reset(seed=0)[0])


def test_seed_takes_effect_at_the_next_reset(sb3):
    v = sb3.VecEnv(num_envs=3, seed=0)
    for s in (1, 2**64 - 1, np.uint64(7)):
        v.seed(s)
        assert np.array_equal(v.reset(), batchsim.VectorEnv(num_envs=3).reset(seed=int(s))[0])
    assert v.seed(None)[0] is not None


def test_options_fail_one_reset_and_are_forgotten(sb3):
    v = sb3.VecEnv(num_envs=3, seed=0)
    v.set_options({"x": 1})
    with pytest.raises(ValueError, match=r"options: \{'x': 1\} \(allowed: none"):
        v.reset()
    assert v.reset().shape == (3, 12)


@pytest.mark.parametrize("indices", [3, -4, [0, 99], [-5, 1], [True], ["0"]])
def test_indices_out_of_range_are_refused(sb3, indices):
    v = sb3.VecEnv(num_envs=3, seed=0)
    with pytest.raises(IndexError, match=r"indices: .* is not an environment index \(allowed: integers in \[-3, 3\)\)"):
        v.get_attr("approach", indices=indices)
    with pytest.raises(IndexError, match=r"indices"):
        v.set_attr("copy", True, indices=indices)
    assert v.venv_native.copy is False
    v.step(np.zeros((3, 2), np.float32))
    after_step = v.venv_native._obs.copy()
    with pytest.raises(IndexError, match=r"indices"):
        v.env_method("reset", seed=1, indices=indices)
    assert np.array_equal(v.venv_native._obs, after_step)  # not called
    with pytest.raises(IndexError, match=r"indices"):
        v.env_is_wrapped(gym.Wrapper, indices=indices)


def test_indices_in_range(sb3):
    v = sb3.VecEnv(num_envs=3, seed=0)
    assert v.get_attr("approach", indices=[0, -1]) == ["co-opt", "co-opt"]
    assert v.get_attr("num_envs") == [3, 3, 3]
    assert v.env_is_wrapped(gym.Wrapper, indices=np.int64(2)) == [False]
    v.set_attr("copy", True, indices=[1])
    assert v.venv_native.copy is True


def test_step_and_reset_after_close_raise(sb3):
    v = sb3.VecEnv(num_envs=2, seed=0)
    v.reset()
    v.close()
    v.close()
    with pytest.raises(ValueError, match=r"step: the environment is closed"):
        v.step(np.zeros((2, 2), np.float32))
    with pytest.raises(ValueError, match=r"reset: the environment is closed"):
        v.reset()


def test_masked_actions_are_refused(sb3):
    """SB3's ``step`` passes the actions on as they are (no ``np.asarray``,
    which would drop the mask), so a masked array is refused as
    :class:`batchsim.VectorEnv` refuses it."""
    v = sb3.VecEnv(num_envs=2, seed=0)
    v.reset()
    a = np.ma.masked_array(np.full((2, 2), 0.5, np.float32), mask=[[True, False], [False, False]])
    with pytest.raises(ValueError, match=r"actions: a numpy masked array is not supported"):
        v.step(a)
    with pytest.raises(ValueError, match=r"invalid value for `seed`: a numpy masked array"):
        v.seed(np.ma.masked_array(3, mask=True))
    assert v.step([[0.0, 0.0], [0.0, 0.0]])[0].shape == (2, 12)  # lists still work (as arrays)
