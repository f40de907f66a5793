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
``reset()`` (seed ``s`` for the whole batch, as ``batchsim eval --seed s``).

All environments share one engine, so ``get_attr`` / ``env_method`` read or
call the attribute once on the underlying :class:`batchsim.VectorEnv` and
return that result for every index; ``set_attr`` sets it there.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv as _SB3VecEnv

from .vector import EPISODE_KEYS, VectorEnv as _VectorEnv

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
        if any(self._options):
            raise ValueError(f"options: {self._options[0]} (allowed: none; use config / overrides)")
        seed = self._seeds[0]
        obs, _ = self.venv_native.reset(seed=None if seed is None else int(seed) % 2**64)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        if self._actions is None:
            raise ValueError("step_wait() without step_async(actions)")
        actions, self._actions = self._actions, None
        obs, rewards, term, trunc, infos = self.venv_native.step(np.asarray(actions))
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
        value = getattr(self.venv_native, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self.venv_native, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        result = getattr(self.venv_native, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self):
        raise NotImplementedError("the batchsim engine does not render")

    @property
    def config_toml(self) -> str:
        """The effective config as TOML."""
        return self.venv_native.config_toml
