"""Threads and the end of an environment's life: ``Policy.act`` from
several Python threads at once (large batches release the GIL) finishes;
one environment driven from several threads at once raises a clear
``RuntimeError`` in the thread that finds it busy (and finishes); and
``step`` / ``reset`` after ``close()`` raise instead of stepping a closed
environment."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest

import batchsim

# Three threads acting in a loop, two on batches large enough to release the
# GIL (> 64 rows), one on small batches; in a fresh interpreter, so that a
# deadlock fails the test (the subprocess's timeout) instead of hanging the
# test run. A deterministic policy must give every thread the actions it
# gives one thread alone.
THREADS = """
import sys, threading, time
import numpy as np, batchsim
name = sys.argv[1]
p = batchsim.Policy.load(name) if name.startswith("/") else batchsim.Policy.builtin(name)
rng = np.random.default_rng(0)
big = rng.uniform(-1, 1, (4096, p.obs_dim)).astype(np.float32)
batches = {"big": [big, big[:65].copy()], "small": [big[:3].copy(), big[0].copy()], "65": [big[:65].copy()]}
want = {k: [p.act(x) for x in xs] for k, xs in batches.items()}
same = []
def loop(k):
    end = time.monotonic() + 1.5
    while time.monotonic() < end:
        got = [p.act(x) for x in batches[k]]
        same.append(all(np.array_equal(g, w) for g, w in zip(got, want[k])))
ts = [threading.Thread(target=loop, args=(k,), daemon=True) for k in batches]
for t in ts:
    t.start()
for t in ts:
    t.join(30)
print("alive", sum(t.is_alive() for t in ts), "rounds", len(same), "same", all(same), flush=True)
"""


@pytest.mark.parametrize(
    "policy,deterministic", [("actor", True), ("idm", True), ("constant:0.5", True), ("random", False)]
)
def test_policy_act_from_several_threads_finishes(policy, deterministic, request):
    if policy == "actor":  # a trained actor (tiny_run: conftest.py)
        policy = str(request.getfixturevalue("tiny_run"))
    try:
        p = subprocess.run(
            [sys.executable, "-c", textwrap.dedent(THREADS), policy],
            capture_output=True,
            text=True,
            timeout=90,
        )
    except subprocess.TimeoutExpired:
        pytest.fail("Policy.act from three threads deadlocked (no exit within 90 s)")
    assert p.returncode == 0, p.stderr[-2000:]
    alive, rounds, same = p.stdout.split()[1::2]
    assert alive == "0" and int(rounds) > 3, p.stdout
    if deterministic:
        assert same == "True", p.stdout


def test_vector_env_refuses_step_and_reset_after_close():
    env = batchsim.VectorEnv(num_envs=3, seed=0)
    env.reset(seed=0)
    env.step(np.zeros((3, 2), np.float32))
    env.close()
    env.close()  # twice is fine
    with pytest.raises(ValueError, match=r"step: the environment is closed"):
        env.step(np.zeros((3, 2), np.float32))
    with pytest.raises(ValueError, match=r"reset: the environment is closed"):
        env.reset(seed=0)
    with pytest.raises(ValueError, match=r"reset: the environment is closed"):
        env.reset()


def test_single_env_refuses_step_and_reset_after_close():
    for env in (batchsim.MergeEnv(seed=0), gym.make("batchsim/Merge-v0")):
        env.reset(seed=0)
        env.step(np.zeros(2, np.float32))
        env.close()
        env.close()
        with pytest.raises(ValueError, match=r"step: the environment is closed"):
            env.step(np.zeros(2, np.float32))
        with pytest.raises(ValueError, match=r"reset: the environment is closed"):
            env.reset(seed=0)


# Two or three threads driving one environment at once (step and reset; the
# vector env's step releases the GIL for a while), one more reading its
# properties; in a fresh interpreter, so that a deadlock fails the test (the
# subprocess's timeout) instead of hanging the test run. A call that finds
# the environment busy raises a RuntimeError saying so (never pyo3's
# "Already borrowed") and steps nothing; the properties always read; the
# environment works as before once one thread drives it again. "core" is
# the engine (_core.Env) without the Python layer's check, which raises the
# same error.
ENV_THREADS = """
import json, sys, threading, time
import numpy as np, batchsim
class Core:  # the engine without the Python layer's check (_core.Env's own)
    def __init__(self, seed):
        self.e = batchsim._core.Env(2048, seed=seed)
        self.num_envs, self.act_dim, self.approach, self.config_toml = 2048, self.e.act_dim, None, None
        self.obs = self.e.views()["obs"]
    def reset(self, seed):
        self.e.reseed(seed)
    def step(self, a):
        self.e.step(a)
        return (self.obs,)
kind = sys.argv[1]
make = {"vector": lambda: batchsim.VectorEnv(num_envs=2048, seed=0), "single": lambda: batchsim.MergeEnv(seed=0),
        "core": lambda: Core(0)}[kind]
env = make()
env.reset(seed=0)
a = np.zeros(env.act_dim if kind == "single" else (env.num_envs, env.act_dim), np.float32)
errors, calls = set(), []
def drive(what):
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        try:
            env.step(a) if what == "step" else env.reset(seed=1)
            calls.append(what)
        except Exception as e:
            errors.add(f"{type(e).__name__}: {e}")
def read():
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        try:
            env.config_toml, env.approach
            if kind == "vector":
                env.threads
        except Exception as e:
            errors.add(f"read: {type(e).__name__}: {e}")
ts = [threading.Thread(target=f, args=args, daemon=True) for f, args in
      [(drive, ("step",)), (drive, ("step",)), (drive, ("reset",)), (read, ())]]
for t in ts:
    t.start()
for t in ts:
    t.join(30)
ref = make()
env.reset(seed=0), ref.reset(seed=0)
same = all(np.array_equal(env.step(a)[0], ref.step(a)[0]) for _ in range(5))
print(json.dumps({"alive": sum(t.is_alive() for t in ts), "calls": len(calls),
                  "errors": sorted(errors), "same": bool(same)}), flush=True)
"""


@pytest.mark.parametrize("kind", ["vector", "single", "core"])
def test_one_env_driven_from_several_threads_raises_a_clear_error(kind):
    try:
        p = subprocess.run(
            [sys.executable, "-c", textwrap.dedent(ENV_THREADS), kind], capture_output=True, text=True, timeout=90
        )
    except subprocess.TimeoutExpired:
        pytest.fail("step / reset of one env from three threads deadlocked (no exit within 90 s)")
    assert p.returncode == 0, p.stderr[-2000:]
    r = json.loads(p.stdout)
    assert r["alive"] == 0 and r["calls"] > 3, r
    busy = r"RuntimeError: (step|reset): the environment is in use by another thread \(step and reset one " \
           r"environment from one thread at a time; give each thread its own\)"
    assert r["errors"], r  # the threads did collide
    assert all(re.fullmatch(busy, e) for e in r["errors"]), r["errors"]
    assert r["same"], r
