"""``batchsim.MergeEnv``: one merge environment as a :class:`gymnasium.Env`
(``gymnasium.make("batchsim/Merge-v0")``).

It is environment 0 of the engine with one environment: seed S gives the
episodes of environment 0 of ``batchsim eval --seed S`` (and of
``VectorEnv(seed=S)``). Between two episodes the engine runs the
inter-episode traffic buffer, so ``reset()`` after an episode ended returns
the next episode of the same traffic stream.
"""

from __future__ import annotations

import threading
from typing import Any

import gymnasium as gym
import numpy as np

from . import _core
from .vector import (
    _NO_PICKLE,
    EPISODE_KEYS,
    _check_max_episode_steps,
    _check_seed,
    _one_thread,
    action_space,
    observation_space,
)

__all__ = ["MergeEnv"]


class MergeEnv(gym.Env):
    """A single on-ramp merging episode at a time.

    Arguments as :class:`batchsim.VectorEnv` (``approach``, ``seed``,
    ``config``, ``overrides``). ``step`` takes an ``(act_dim,)`` float32 or
    float64 array; on the step that ends an episode ``info`` holds the
    episode's statistics (:data:`batchsim.EPISODE_KEYS`), otherwise it is
    empty. Observations are fresh arrays. ``step`` and ``reset`` after
    ``close()`` raise ``ValueError``; while another thread steps or resets
    it, ``RuntimeError`` (one thread at a time, as for ``VectorEnv``).
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        approach: str | None = None,
        seed: int = 0,
        config: Any = None,
        overrides: Any = None,
        render_mode: str | None = None,
        max_episode_steps: int | None = None,
    ):
        self._busy = threading.Lock()  # held by the running step or reset (_one_thread)
        _check_seed(seed)
        if render_mode is not None:
            raise ValueError(f"render_mode: {render_mode!r} (allowed: None; the engine does not render)")
        self._core = _core.Env(1, seed=int(seed), approach=approach, config=config, overrides=overrides, threads=1)
        _check_max_episode_steps(max_episode_steps, self._core.max_episode_steps)
        self._config_toml = self._core.config_toml  # not read from the engine while another thread steps it
        self.approach = self._core.approach
        self.obs_dim = self._core.obs_dim
        self.act_dim = self._core.act_dim
        self.observation_space = observation_space(self.obs_dim)
        self.action_space = action_space(self.act_dim)
        self.render_mode = None
        v = self._core.views()
        self._obs = v["obs"]
        self._final_obs = v["final_obs"]
        self._reward = v["reward"]
        self._terminated = v["terminated"]
        self._truncated = v["truncated"]
        self._episode = [(k, v["episode." + k]) for k in EPISODE_KEYS]
        self._actions = np.zeros((1, self.act_dim), dtype=np.float32)
        self._np_random, self._np_random_seed = gym.utils.seeding.np_random(int(seed))
        self._state = "fresh"  # "fresh" | "running" | "ended" | "closed"

    @_one_thread
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """``(obs, {})`` of a new episode. With ``seed``: the first episode of
        that seed. Without: after an ended episode the next one of the same
        stream; right after construction or a reset the same one; in the
        middle of an episode, a restart from a seed drawn from
        ``self.np_random``."""
        self._check_open("reset")
        if options:
            raise ValueError(f"options: {sorted(options)} (allowed: none; use config / overrides)")
        if seed is not None:
            _check_seed(seed)
            super().reset(seed=int(seed))
            self._core.reseed(int(seed))
        elif self._state == "running":
            self._core.reseed(int(self.np_random.integers(0, 2**63)))
        self._state = "fresh"
        return self._obs[0].copy(), {}

    @_one_thread
    def step(self, action):
        self._check_open("step")
        a = action
        if not isinstance(a, np.ndarray):
            raise ValueError(
                f"action: expected a numpy array of shape ({self.act_dim},) and dtype float32 or float64, "
                f"got {type(a).__name__}"
            )
        if isinstance(a, np.ma.MaskedArray):
            raise ValueError(f"action: {_core.MASKED_ARRAY}")  # the engine's own message
        if a.shape != (self.act_dim,):
            raise ValueError(f"action: expected shape ({self.act_dim},), got {a.shape}")
        try:
            self._core.step(a.reshape(1, self.act_dim))
        except ValueError as e:
            raise ValueError(_one_action(str(e))) from None
        terminated = bool(self._terminated[0])
        truncated = bool(self._truncated[0])
        reward = float(self._reward[0])
        if terminated or truncated:
            self._state = "ended"
            obs = self._final_obs[0].copy()
            info = {k: col[0].item() for k, col in self._episode}
        else:
            self._state = "running"
            obs = self._obs[0].copy()
            info = {}
        return obs, reward, terminated, truncated, info

    def close(self) -> None:
        """Mark the environment closed: ``step`` and ``reset`` raise after it
        (closing twice is fine)."""
        self._state = "closed"
        super().close()

    def _check_open(self, what: str) -> None:
        if self._state == "closed":
            raise ValueError(f"{what}: the environment is closed (create a new one)")

    @property
    def config_toml(self) -> str:
        """The effective config as TOML."""
        return self._config_toml

    def __repr__(self) -> str:
        return f"batchsim.MergeEnv(approach={self.approach!r})"

    def __reduce__(self):
        raise TypeError(_NO_PICKLE.format(name="batchsim.MergeEnv"))


def _one_action(message: str) -> str:
    """The engine's message about a batch of actions, said of the one action
    a ``MergeEnv`` steps (``actions: ... for env 0 (index 1)`` →
    ``action: ... (index 1)``)."""
    return message.replace("actions: ", "action: ", 1).replace(" for env 0 (index ", " (index ")
