"""Threads and the end of an environment's life: ``Policy.act`` from
several Python threads at once (large batches release the GIL) finishes,
and ``step`` / ``reset`` after ``close()`` raise instead of stepping a
closed environment."""

from __future__ import annotations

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
