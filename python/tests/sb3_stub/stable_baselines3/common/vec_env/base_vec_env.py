"""The part of SB3 2.x's ``stable_baselines3.common.vec_env.base_vec_env.VecEnv``
that ``batchsim.sb3.VecEnv`` relies on, with SB3's behaviour: the seeds and
options for the next ``reset()`` (``seed``, ``set_options``,
``_reset_seeds``, ``_reset_options``), ``step`` as ``step_async`` then
``step_wait``, ``render_mode`` read with ``get_attr`` in ``__init__``, and
``_get_indices``."""

from __future__ import annotations

import warnings
from copy import deepcopy

import numpy as np


class VecEnv:
    def __init__(self, num_envs, observation_space, action_space):
        self.num_envs = num_envs
        self.observation_space = observation_space
        self.action_space = action_space
        self.reset_infos = [{} for _ in range(num_envs)]
        self._seeds = [None for _ in range(num_envs)]
        self._options = [{} for _ in range(num_envs)]
        try:
            render_modes = self.get_attr("render_mode")
        except AttributeError:
            warnings.warn("The `render_mode` attribute is not defined in your environment.")
            render_modes = [None for _ in range(num_envs)]
        assert all(r == render_modes[0] for r in render_modes)
        self.render_mode = render_modes[0]
        self.metadata = {"render_modes": []}

    def _reset_seeds(self):
        self._seeds = [None for _ in range(self.num_envs)]

    def _reset_options(self):
        self._options = [{} for _ in range(self.num_envs)]

    def step(self, actions):
        self.step_async(actions)
        return self.step_wait()

    def has_attr(self, attr_name):
        try:
            self.get_attr(attr_name)
            return True
        except AttributeError:
            return False

    def seed(self, seed=None):
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        self._seeds = [seed + idx for idx in range(self.num_envs)]
        return self._seeds

    def set_options(self, options=None):
        if options is None:
            options = {}
        if isinstance(options, dict):
            self._options = deepcopy([options] * self.num_envs)
        else:
            self._options = deepcopy(options)

    def _get_indices(self, indices):
        if indices is None:
            indices = range(self.num_envs)
        elif isinstance(indices, int):
            indices = [indices]
        return indices
