"""A stand-in for Stable-Baselines3 in the tests of ``batchsim.sb3`` where
SB3 (and PyTorch) is not installed, as in CI: only the ``VecEnv`` base class
that the adapter subclasses (``common/vec_env/base_vec_env.py``)."""
