"""``python -m batchsim.bench``: env-steps per second of ``batchsim.VectorEnv``
stepped from Python, beside ``batchsim bench env --schedule lockstep`` in the
same run (and EnvPool's highway ``Merge-v0`` where envpool is installed).

Per number of environments and round, alternating (the machine's speed
drifts, so the figures of one round are measured minutes apart at most):

* ``lockstep (binary)`` — ``batchsim bench env --schedule lockstep --json``
  of the command-line binary (``--binary``, ``$BATCHSIM_BIN``, or
  ``target/release/batchsim`` of the repository), under ``constant:0`` and
  ``random``;
* ``lockstep (in-process)`` — the same pipeline through the extension
  (``_core.bench_env``: the library as built for Python);
* ``python constant`` — ``env.step(a)`` with one constant action array: the
  action ``constant:0`` gives the first observation of environment 0 (under
  seq-accel that is ``constant:0`` exactly; under co-opt and seq-power a
  fixed power split that roughly holds the start speed);
* ``python random`` — fresh uniform random actions drawn with numpy every
  step (compare with lockstep ``random``);
* ``python + builtin constant:0`` — ``Policy.builtin("constant:0").act(obs)``
  then ``env.step``: the lockstep run's own work, driven from Python;
* ``envpool Merge-v0`` — if ``import envpool`` works and it has the task.

Env-steps per second exclude creating the environments (the lockstep
figure is ``env_steps_per_s_excluding_fill``).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from . import _core
from .vector import VectorEnv


#: EnvPool's highway ``Merge-v0`` at 256 environments on the project's 2-core
#: machines (issue 35), for the ratio when envpool cannot be measured here.
ENVPOOL_REFERENCE = (21_100, 25_500)


def find_binary(given: str | None) -> str | None:
    """The batchsim command-line binary: ``given``, ``$BATCHSIM_BIN``, the
    repository's ``target/release/batchsim`` (this package's source tree),
    or ``batchsim`` on the PATH."""
    for c in (given, os.environ.get("BATCHSIM_BIN")):
        if c:
            return c
    here = Path(__file__).resolve()
    for up in here.parents:
        cand = up / "target" / "release" / "batchsim"
        if cand.is_file():
            return str(cand)
    return shutil.which("batchsim")


def lockstep_binary(binary: str, envs: int, seconds: float, policy: str, threads: int, approach: str) -> dict:
    cmd = [
        binary, "bench", "env", "--envs", str(envs), "--seconds", str(seconds), "--policy", policy,
        "--schedule", "lockstep", "--threads", str(threads), "--approach", approach, "--json",
    ]  # fmt: skip
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return json.loads(out)


def lockstep_inprocess(envs: int, seconds: float, policy: str, threads: int, approach: str) -> dict:
    return json.loads(
        _core.bench_env(envs=envs, seconds=seconds, policy=policy, threads=threads, schedule="lockstep", approach=approach)
    )


def python_loop(envs: int, seconds: float, mode: str, threads: int, approach: str, seed: int = 0) -> dict:
    env = VectorEnv(num_envs=envs, approach=approach, seed=seed, threads=threads or None)
    obs, _ = env.reset(seed=seed)
    ad = env.act_dim
    builtin = _core.Policy.builtin("constant:0", approach=approach)
    if mode == "constant":
        row = builtin.act(obs[0].copy())
        actions = np.tile(row, (envs, 1)).astype(np.float32)
    rng = np.random.default_rng(seed)
    steps = episodes = collisions = 0
    windows = []
    t_start = time.perf_counter()
    t_w, n_w = t_start, 0
    while True:
        if mode == "random":
            actions = rng.uniform(-1.0, 1.0, size=(envs, ad)).astype(np.float32)
        elif mode == "builtin":
            actions = builtin.act(obs)
        obs, _, _, _, infos = env.step(actions)
        steps += envs
        n_w += envs
        if infos:
            m = infos["_final_info"]
            episodes += int(m.sum())
            collisions += int(infos["final_info"]["collision"][m].sum())
        now = time.perf_counter()
        if now - t_w >= seconds / 10:
            windows.append(n_w / (now - t_w))
            t_w, n_w = now, 0
        if now - t_start >= seconds:
            break
    wall = time.perf_counter() - t_start
    env.close()
    return {
        "env_steps": steps,
        "env_steps_per_s": steps / wall,
        "window_median": float(np.median(windows)) if windows else steps / wall,
        "episodes": episodes,
        "collisions": collisions,
    }


def envpool_loop(envs: int, seconds: float, threads: int) -> dict | None:
    try:
        import envpool  # noqa: F401
    except Exception:
        return None
    try:
        import envpool

        e = envpool.make_gymnasium("Merge-v0", num_envs=envs, num_threads=threads or os.cpu_count())
    except Exception as err:  # no such task in this envpool
        return {"error": str(err).splitlines()[0][:200]}
    e.reset()
    space = e.action_space
    steps = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        if hasattr(space, "n"):
            a = np.random.randint(space.n, size=envs)
        else:
            a = np.random.uniform(space.low, space.high, size=(envs, *space.shape)).astype(space.dtype)
        e.step(a)
        steps += envs
    wall = time.perf_counter() - t0
    e.close()
    return {"env_steps": steps, "env_steps_per_s": steps / wall}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m batchsim.bench", description=__doc__.split("\n\n")[0])
    ap.add_argument("--envs", type=int, nargs="+", default=[256, 4096])
    ap.add_argument("--seconds", type=float, default=3.0, help="seconds per measurement")
    ap.add_argument("--rounds", type=int, default=2, help="alternating rounds per size")
    ap.add_argument("--threads", type=int, default=0, help="engine threads (0 = all cores)")
    ap.add_argument("--approach", default="co-opt")
    ap.add_argument("--binary", default=None, help="the batchsim binary (default: $BATCHSIM_BIN, target/release)")
    ap.add_argument("--no-envpool", action="store_true")
    ap.add_argument("--json", action="store_true", help="print every figure as JSON at the end")
    args = ap.parse_args(argv)

    binary = find_binary(args.binary)
    print(f"# batchsim.bench {datetime.date.today()} on {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} CPUs, Python {platform.python_version()}; binary: {binary or 'not found'}")
    results: list[dict] = []

    def record(envs: int, rnd: int, name: str, r: dict | None) -> None:
        if r is None:
            return
        r = dict(r, envs=envs, round=rnd, name=name)
        results.append(r)
        if "error" in r:
            print(f"{envs:>6} {rnd:>3}  {name:<30} {r['error']}")
            return
        rate = r.get("env_steps_per_s_excluding_fill", r.get("env_steps_per_s"))
        r["rate"] = rate
        extra = ""
        if "probe_ghz" in r:
            p = r["probe_ghz"]
            extra = f"  probe {p.get('before') or 0:.2f}/{p.get('after') or 0:.2f} GHz"
        if "episodes" in r:
            extra += f"  episodes {r['episodes']}, collisions {r.get('collisions', 0)}"
        print(f"{envs:>6} {rnd:>3}  {name:<30} {rate / 1e6:8.3f} M env-steps/s{extra}", flush=True)

    print(f"{'envs':>6} {'rnd':>3}  {'what':<30} {'rate':>8}")
    for envs in args.envs:
        for rnd in range(args.rounds):
            for pol in ("constant:0", "random"):
                if binary:
                    try:
                        r = lockstep_binary(binary, envs, args.seconds, pol, args.threads, args.approach)
                    except (OSError, subprocess.CalledProcessError) as err:
                        r = {"error": f"{binary}: {err}"}
                    record(envs, rnd, f"lockstep (binary) {pol}", r)
                record(envs, rnd, f"lockstep (in-process) {pol}",
                       lockstep_inprocess(envs, args.seconds, pol, args.threads, args.approach))
            for mode in ("constant", "random", "builtin"):
                label = {"constant": "python constant", "random": "python random",
                         "builtin": "python + builtin constant:0"}[mode]
                record(envs, rnd, label, python_loop(envs, args.seconds, mode, args.threads, args.approach))
            if not args.no_envpool:
                record(envs, rnd, "envpool Merge-v0", envpool_loop(envs, args.seconds, args.threads))

    # Ratios within each round: Python against lockstep of the same kind.
    print("\nratios (same round):")
    for envs in args.envs:
        for rnd in range(args.rounds):
            got = {r["name"]: r["rate"] for r in results if r["envs"] == envs and r["round"] == rnd and "rate" in r}
            line = []
            for py, ls in (("python constant", "constant:0"), ("python + builtin constant:0", "constant:0"),
                           ("python random", "random")):
                for kind in ("binary", "in-process"):
                    ref = got.get(f"lockstep ({kind}) {ls}")
                    if ref and py in got:
                        line.append(f"{py} / lockstep ({kind}) {ls} = {got[py] / ref:.3f}")
            if "envpool Merge-v0" not in got and "python constant" in got and envs == 256:
                lo, hi = ENVPOOL_REFERENCE
                line.append(f"python constant / envpool reference ({lo}-{hi} env-steps/s at 256 envs) = "
                            f"{got['python constant'] / hi:.0f}-{got['python constant'] / lo:.0f}x")
            if "envpool Merge-v0" in got and "python constant" in got:
                line.append(f"python constant / envpool = {got['python constant'] / got['envpool Merge-v0']:.0f}x")
            print(f"{envs:>6} {rnd:>3}  " + "\n            ".join(line))
    # The machine's speed drifts within a run: the median over rounds of
    # each round's ratio is the figure to quote.
    print("\nmedian (range) over rounds of the per-round ratios:")
    for envs in args.envs:
        for py, ls in (("python constant", "constant:0"), ("python + builtin constant:0", "constant:0"),
                       ("python random", "random")):
            for kind in ("binary", "in-process"):
                rs = []
                for rnd in range(args.rounds):
                    got = {r["name"]: r["rate"] for r in results
                           if r["envs"] == envs and r["round"] == rnd and "rate" in r}
                    ref = got.get(f"lockstep ({kind}) {ls}")
                    if ref and py in got:
                        rs.append(got[py] / ref)
                if rs:
                    print(f"{envs:>6}  {py} / lockstep ({kind}) {ls}: {statistics.median(rs):.3f} "
                          f"({min(rs):.3f}-{max(rs):.3f}, {len(rs)} rounds)")
    if args.json:
        print(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
