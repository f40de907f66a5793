"""batchsim from Python: the batched on-ramp merging + PHEV power-split
environment of the ``batchsim`` engine (docs/PYTHON.md).

* :class:`VectorEnv` — a :class:`gymnasium.vector.VectorEnv` stepping
  ``num_envs`` environments on the engine's threads (autoreset in the same
  step; ``step`` returns views of the engine's buffers);
* :class:`MergeEnv` — one environment as a :class:`gymnasium.Env`,
  registered as ``batchsim/Merge-v0`` (``gymnasium.make`` gives it,
  ``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")`` the
  native :class:`VectorEnv`);
* :class:`Policy` — a trained actor (``Policy.load(run_folder)``) or a
  built-in policy (``Policy.builtin("idm")``), ``act(obs)`` on numpy arrays;
* ``batchsim.sb3.VecEnv`` — a Stable-Baselines3 ``VecEnv`` (needs
  stable-baselines3, imported only when ``batchsim.sb3`` is used);
* ``python -m batchsim.bench`` — env-steps per second from Python beside
  ``batchsim bench env``.
"""

from __future__ import annotations

import importlib

import gymnasium as gym

from . import _core
from ._core import Policy
from .env import MergeEnv
from .vector import EPISODE_KEYS, VectorEnv

__all__ = ["VectorEnv", "MergeEnv", "Policy", "EPISODE_KEYS", "config_toml", "ENV_ID"]
__version__ = _core.__version__

#: The gymnasium id of the merge environment.
ENV_ID = "batchsim/Merge-v0"


def config_toml(approach=None, config=None, overrides=None) -> str:
    """The effective config of these arguments as TOML (``batchsim config``)."""
    return _core.config_toml(approach=approach, config=config, overrides=overrides)


if ENV_ID not in gym.registry:
    gym.register(
        id=ENV_ID,
        entry_point="batchsim.env:MergeEnv",
        vector_entry_point="batchsim.vector:VectorEnv",
    )


def __getattr__(name):
    # `batchsim.sb3` after a plain `import batchsim`, without importing
    # Stable-Baselines3 before it is used. Without it the attribute is
    # missing (an AttributeError saying why, so that `hasattr` and `getattr`
    # with a default work); `import batchsim.sb3` raises the ImportError.
    if name in ("sb3", "bench"):
        try:
            return importlib.import_module(f".{name}", __name__)
        except ImportError as e:
            raise AttributeError(f"module 'batchsim' has no attribute {name!r}: {e}") from e
    raise AttributeError(f"module 'batchsim' has no attribute {name!r}")
