"""``batchsim.VectorEnv``: the batched merge environment as a
:class:`gymnasium.vector.VectorEnv` (autoreset in the same step).

The engine steps every environment on its own threads with the GIL released.
The arrays ``step`` and ``reset`` return are **views of the engine's own
buffers**: the next ``step`` or ``reset`` overwrites them in place, and no
observation block is allocated per step. Keep one with ``.copy()``, or
create the environment with ``copy=True`` to get fresh arrays every step.

One thread at a time steps and resets an environment: a ``step`` or
``reset`` that finds another thread's running raises ``RuntimeError`` at
once (it waits for no lock, so it cannot deadlock with the GIL). Calls are
not queued instead, since the returned arrays are views that the other
thread's step would overwrite.
"""

from __future__ import annotations

import functools
import threading
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

from . import _core

__all__ = ["VectorEnv", "EPISODE_KEYS", "observation_space", "action_space"]


#: Statistics of an ended episode, in ``infos["final_info"]`` (vector env)
#: and in the last step's ``info`` (single env): the paper's Table II
#: quantities, the reward terms summed over the episode and the start state
#: (docs/PYTHON.md lists them). The engine's own table of the columns
#: (``python/src/episodes.rs``) defines them and their order.
EPISODE_KEYS: tuple[str, ...] = tuple(_core.EPISODE_KEYS)

# Observation layout (docs/MODEL.md §5): which entries are speeds (≥ 0).
_SPEEDS_COOPT = (1, 3, 5, 9, 11)
_SPEEDS_SEQ = (1, 3, 5, 8, 10)


def observation_space(obs_dim: int) -> gym.spaces.Box:
    """The scaled observation of one environment: positions d/200 m,
    speeds v/29.06 m/s (≥ 0), acceleration a/4.5 m/s², SOC (co-opt only)."""
    low = np.full(obs_dim, -np.inf, dtype=np.float32)
    for i in _SPEEDS_COOPT if obs_dim == 12 else _SPEEDS_SEQ:
        low[i] = 0.0
    high = np.full(obs_dim, np.inf, dtype=np.float32)
    return gym.spaces.Box(low, high, dtype=np.float32)


def action_space(act_dim: int) -> gym.spaces.Box:
    """Actions of one environment in [−1, 1] (docs/MODEL.md §4)."""
    return gym.spaces.Box(-1.0, 1.0, shape=(act_dim,), dtype=np.float32)


def _one_thread(method):
    """``method`` (an env's ``step`` or ``reset``) run by one thread at a
    time: a call while another thread's runs raises ``RuntimeError`` (it
    only tries the env's ``_busy`` lock, never waits for it)."""
    what = method.__name__

    @functools.wraps(method)
    def one_thread(self, *args, **kwargs):
        if not self._busy.acquire(blocking=False):
            raise RuntimeError(f"{what}: {_core.IN_USE}")  # the engine's own message
        try:
            return method(self, *args, **kwargs)
        finally:
            self._busy.release()

    return one_thread


class VectorEnv(gym.vector.VectorEnv):
    """``num_envs`` on-ramp merging episodes stepped together by the engine.

    Args:
        num_envs: number of environments.
        approach: ``"co-opt"`` (action [P_eng, P_cb], 12 observations),
            ``"seq-power"`` (P_d, 11) or ``"seq-accel"`` (a_d, 11); ``None``
            keeps the config's ``run.approach`` (co-opt by default), as
            ``--approach`` does on the command line.
        seed: seed of the environments' streams (``batchsim eval --seed``).
        config: a TOML file path or a dict of sections (``{"reward":
            {"w_gap": 0.0}}``), as ``--config``; missing keys take defaults.
        overrides: ``{"section.key": value}`` (or a list of
            ``"section.key=value"`` strings), as repeated ``--set``.
        threads: engine threads; ``None`` (or 0) for one per core, at most
            1024.
        copy: ``True`` to return fresh arrays from ``step``/``reset`` instead
            of views that the next step overwrites.

    ``num_envs`` is at most 10 000 000 (the config's ``run.envs`` limit),
    and the environments must fit in the memory available (refused before
    anything is allocated, as on the command line). Bad values raise
    ``ValueError`` with the command line's message (field, value, what is
    allowed); a missing config file ``FileNotFoundError``. ``step`` and
    ``reset`` after ``close()`` raise ``ValueError``.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 256,
        approach: str | None = None,
        seed: int = 0,
        config: Any = None,
        overrides: Any = None,
        threads: int | None = None,
        copy: bool = False,
        render_mode: str | None = None,
        max_episode_steps: int | None = None,
    ):
        self._busy = threading.Lock()  # held by the running step or reset (_one_thread)
        # num_envs and threads are checked by the engine (their limits are its own).
        _check_seed(seed)
        if not isinstance(copy, (bool, np.bool_)):
            raise ValueError(f"invalid value for `copy`: {copy!r} (allowed: True or False)")
        if render_mode is not None:
            raise ValueError(f"render_mode: {render_mode!r} (allowed: None; the engine does not render)")
        self._core = _core.Env(
            num_envs,
            seed=int(seed),
            approach=approach,
            config=config,
            overrides=overrides,
            threads=threads,
        )
        _check_max_episode_steps(
            max_episode_steps, self._core.max_episode_steps, "; change it with overrides={'run.episode_s': ...}"
        )
        self.num_envs = self._core.num_envs
        self.approach = self._core.approach
        self.obs_dim = self._core.obs_dim
        self.act_dim = self._core.act_dim
        self.max_episode_steps = self._core.max_episode_steps
        # Read here, not from the engine while another thread steps it.
        self._config_toml = self._core.config_toml
        self._threads = self._core.threads
        self.copy = bool(copy)
        self.render_mode = None
        self.single_observation_space = observation_space(self.obs_dim)
        self.single_action_space = action_space(self.act_dim)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        v = self._core.views()
        self._obs = v["obs"]
        self._final_obs = v["final_obs"]
        self._rewards = v["reward"]
        self._terminations = v["terminated"]
        self._truncations = v["truncated"]
        self._ended = v["ended"]
        mask = v["episode_mask"]
        self._mask = mask
        final_info: dict[str, np.ndarray] = {}
        for k in EPISODE_KEYS:
            final_info[k] = v["episode." + k]
            final_info["_" + k] = mask
        self._final_info = final_info
        self._final_obs_rows = np.empty(self.num_envs, dtype=object)  # infos["final_obs"]
        self._rows_set: list[int] = []
        self._seed = int(seed)
        self._np_random, self._np_random_seed = gym.utils.seeding.np_random(int(seed))
        self._fresh = True  # no step since the environments were (re)started

    # -- gymnasium API --------------------------------------------------

    @_one_thread
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start every environment afresh and return ``(obs, {})``.

        ``seed`` restarts the streams from that seed (the same episodes as
        ``batchsim eval --seed``). Without one, right after construction or
        a reset the environments stay as they are (so ``VectorEnv(seed=S)
        .reset()`` gives seed S's episodes); otherwise they restart from a
        seed drawn from ``self.np_random``. ``options`` takes no keys.
        """
        self._check_open("reset")
        if options:
            raise ValueError(f"options: {sorted(options)} (allowed: none; use config / overrides)")
        if seed is not None:
            _check_seed(seed)
            super().reset(seed=int(seed))
            self._restart(int(seed))
        elif not self._fresh:
            self._restart(int(self.np_random.integers(0, 2**63)))
        self._fresh = True
        obs = self._obs.copy() if self.copy else self._obs
        return obs, {}

    @_one_thread
    def step(self, actions):
        """Step every environment; ``actions`` is a ``(num_envs, act_dim)``
        float32 or float64 numpy array (finite; clipped to [−1, 1], float64
        values before they become float32).

        Returns ``(obs, rewards, terminations, truncations, infos)``; where an
        episode ended, ``obs`` already holds the next episode's first
        observation and ``infos`` holds ``final_obs`` / ``final_info`` (with
        ``_final_obs`` / ``_final_info`` masks): the ended episode's last
        observation and its statistics (:data:`EPISODE_KEYS`).
        """
        self._check_open("step")
        k = self._core.step(actions)
        self._fresh = False
        infos: dict[str, Any] = {}
        if k:
            ended = self._ended[:k].tolist()
            rows = self._final_obs[ended]  # a copy: its rows are safe to keep
            if self.copy:
                final_obs = np.empty(self.num_envs, dtype=object)  # all None
                mask = self._mask.copy()
                final_info = {key: (mask if key[0] == "_" else a.copy()) for key, a in self._final_info.items()}
            else:
                # One object array, reused: None again where the last step had rows.
                final_obs = self._final_obs_rows
                for e in self._rows_set:
                    final_obs[e] = None
                self._rows_set = ended
                mask = self._mask
                final_info = dict(self._final_info)
            for j, e in enumerate(ended):
                final_obs[e] = rows[j]
            infos = {
                "final_obs": final_obs,
                "_final_obs": mask,
                "final_info": final_info,
                "_final_info": mask,
            }
        if self.copy:
            return (
                self._obs.copy(),
                self._rewards.copy(),
                self._terminations.copy(),
                self._truncations.copy(),
                infos,
            )
        return self._obs, self._rewards, self._terminations, self._truncations, infos

    def close_extras(self, **kwargs):
        pass

    # -- batchsim extras ------------------------------------------------

    @property
    def config_toml(self) -> str:
        """The effective config as TOML (what ``batchsim config`` prints)."""
        return self._config_toml

    @property
    def threads(self) -> int:
        """The engine's worker threads."""
        return self._threads

    def _check_open(self, what: str) -> None:
        if self.closed:
            raise ValueError(f"{what}: the environment is closed (create a new one)")

    def _restart(self, seed: int) -> None:
        self._seed = seed
        self._core.reseed(seed)

    def __repr__(self) -> str:
        return f"batchsim.VectorEnv(num_envs={self.num_envs}, approach={self.approach!r})"

    def __reduce__(self):
        raise TypeError(_NO_PICKLE.format(name="batchsim.VectorEnv"))


#: Why an env is not pickled or copied (``copy``, ``deepcopy``, ``pickle``).
_NO_PICKLE = (
    "{name} cannot be pickled or copied: it owns the engine's buffers and threads; create one "
    "in each process or worker instead, e.g. gymnasium.vector.AsyncVectorEnv([lambda s=s: "
    "batchsim.MergeEnv(seed=s) for s in range(4)])"
)


def _check_max_episode_steps(given: Any, steps: int, hint: str = "") -> None:
    """``max_episode_steps`` (gymnasium's argument) is ``None`` or the
    engine's ``steps``; a numpy masked value is refused, not compared."""
    if given is None:
        return
    try:
        same = not isinstance(given, np.ma.MaskedArray) and bool(given == steps)
    except (TypeError, ValueError):  # an array of several values
        same = False
    if not same:
        raise ValueError(
            f"max_episode_steps: {given!r} (allowed: {steps}, set by run.episode_s / run.dt{hint})"
        )


def _check_seed(seed: Any) -> None:
    """A seed is an integer in [0, 2^64) (a Python or numpy integer, not a
    bool): the engine's own check (``_core.check_seed``)."""
    _core.check_seed(seed)
