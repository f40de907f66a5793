"""``batchsim.sb3.VecEnv``: the batched merge environment as a
Stable-Baselines3 ``VecEnv`` (needs ``stable-baselines3``, which batchsim
does not depend on; this module imports it).

    from stable_baselines3 import PPO
    import batchsim
    model = PPO("MlpPolicy", batchsim.sb3.VecEnv(num_envs=256)).learn(500_000)

SB3's conventions, as its ``DummyVecEnv`` keeps them: ``step_wait`` returns
fresh arrays (observations, float32 rewards, bool dones) and one info dict
per environment with ``TimeLimit.truncated``; where an episode ended, the
info also has ``terminal_observation`` (the ended episode's last
observation; the returned row is already the next episode's first), an
SB3-style ``episode`` record ``{"r", "l", "t"}`` (so ``ep_rew_mean`` is
logged without a Monitor) and the episode's statistics
(:data:`batchsim.EPISODE_KEYS`). ``seed(s)`` takes effect at the next
``reset()`` (seed ``s`` for the whole batch, as ``batchsim eval --seed s``;
an integer in [0, 2^64), checked as :class:`batchsim.VectorEnv` checks it).
``set_options`` takes no keys: the next ``reset()`` raises ``ValueError``
and forgets them.

All environments share one engine, so ``get_attr`` / ``env_method`` read or
call the attribute once on the underlying :class:`batchsim.VectorEnv` and
return that result for every index; ``set_attr`` sets it there. Indices
outside ``[-num_envs, num_envs)`` raise ``IndexError``, as SB3's
``DummyVecEnv`` does. After ``close()``, ``step`` and ``reset`` raise
``ValueError``.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

try:
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv as _SB3VecEnv
except ImportError as e:
    raise ImportError(
        "batchsim.sb3 needs Stable-Baselines3 >= 2.0, which batchsim does not install: "
        f"pip install stable-baselines3 ({e})",
        name=e.name,
    ) from e

from .vector import EPISODE_KEYS, VectorEnv as _VectorEnv, _check_seed

__all__ = ["VecEnv"]


class VecEnv(_SB3VecEnv):
    """``num_envs`` merge environments for Stable-Baselines3 (arguments as
    :class:`batchsim.VectorEnv`)."""

    def __init__(
        self,
        num_envs: int = 1,
        approach: str | None = None,
        seed: int = 0,
        config: Any = None,
        overrides: Any = None,
        threads: int | None = None,
    ):
        self.venv_native = _VectorEnv(
            num_envs=num_envs, approach=approach, seed=seed, config=config, overrides=overrides, threads=threads
        )
        self._actions: np.ndarray | None = None
        self._t0 = time.time()
        super().__init__(
            self.venv_native.num_envs,
            self.venv_native.single_observation_space,
            self.venv_native.single_action_space,
        )

    # -- SB3 API ----------------------------------------------------------

    def reset(self):
        seed, options = self._seeds[0], self._options
        # Forgotten first: bad options (or a bad seed) fail this reset only.
        self._reset_seeds()
        self._reset_options()
        bad = [o for o in options if o]
        if bad:
            raise ValueError(f"options: {bad[0]} (allowed: none; use config / overrides)")
        obs, _ = self.venv_native.reset(seed=seed)  # which checks the seed
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs.copy()

    def seed(self, seed: int | None = None):
        """Seed ``seed`` (an integer in [0, 2^64); ``None`` draws one) for
        the next ``reset()``."""
        if seed is not None:
            _check_seed(seed)
            seed = int(seed)
        return super().seed(seed)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        if self._actions is None:
            raise ValueError("step_wait() without step_async(actions)")
        actions, self._actions = self._actions, None
        # asanyarray, not asarray: a masked array keeps its mask and is refused.
        obs, rewards, term, trunc, infos = self.venv_native.step(np.asanyarray(actions))
        dones = term | trunc
        timeouts = trunc & ~term
        buf = [{"TimeLimit.truncated": bool(t)} for t in timeouts.tolist()]
        if infos:
            final_obs = infos["final_obs"]
            fi = infos["final_info"]
            now = round(time.time() - self._t0, 6)
            for e in np.flatnonzero(infos["_final_obs"]).tolist():
                info = buf[e]
                info["terminal_observation"] = final_obs[e]
                stats = {k: fi[k][e].item() for k in EPISODE_KEYS}
                info.update(stats)
                info["episode"] = {"r": stats["return"], "l": stats["length"], "t": now}
        return obs.copy(), rewards.copy(), dones, buf

    def close(self) -> None:
        self.venv_native.close()

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        indices = self._checked_indices(indices)
        value = getattr(self.venv_native, attr_name)
        return [value for _ in indices]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        self._checked_indices(indices)
        setattr(self.venv_native, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        indices = self._checked_indices(indices)
        result = getattr(self.venv_native, method_name)(*method_args, **method_kwargs)
        return [result for _ in indices]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._checked_indices(indices)]

    def get_images(self):
        raise NotImplementedError("the batchsim engine does not render")

    @property
    def config_toml(self) -> str:
        """The effective config as TOML."""
        return self.venv_native.config_toml

    def _checked_indices(self, indices) -> list[int]:
        """SB3's ``indices`` (``None``, an int or ints) as a list, each in
        ``[-num_envs, num_envs)`` as ``DummyVecEnv``'s list indexing wants."""
        n = self.num_envs
        if isinstance(indices, np.integer):
            indices = int(indices)
        out = []
        for i in self._get_indices(indices):
            if isinstance(i, (bool, np.bool_)) or not isinstance(i, (int, np.integer)) or not -n <= i < n:
                raise IndexError(f"indices: {i!r} is not an environment index (allowed: integers in [{-n}, {n}))")
            out.append(int(i))
        return out
