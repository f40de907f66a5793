"""The Python loop gives the episodes of the command line: ``batchsim eval``
of a built-in policy or of a trained checkpoint, counted the way ``eval``
counts (the first K episodes to end, in step order then environment
order), and the same error messages."""

from __future__ import annotations

import numpy as np
import pytest

import batchsim
from conftest import eval_json, run_cli


def python_eval(env: batchsim.VectorEnv, act, episodes: int, seed: int) -> dict:
    """What ``batchsim eval --episodes K --seed S`` computes, from Python."""
    obs, _ = env.reset(seed=seed)
    counts = dict(success=0, collision=0, stop=0, truncated=0, saturated=0, merge_behind=0, merge_ahead_p1=0)
    lengths, returns, fuel, elec, jerk = [], [], [], [], []
    env_steps = 0
    while len(lengths) < episodes:
        obs, r, te, tr, infos = env.step(act(obs))
        env_steps += env.num_envs
        if not infos:
            continue
        fi = infos["final_info"]
        for i in np.flatnonzero(infos["_final_info"]):  # environment order
            if len(lengths) == episodes:
                break
            for k in counts:
                counts[k] += bool(fi[k][i])
            lengths.append(int(fi["length"][i]))
            returns.append(float(fi["return"][i]))
            fuel.append(float(fi["cost_fuel_usd"][i]))
            elec.append(float(fi["cost_electricity_usd"][i]))
            jerk.append(float(fi["mean_abs_jerk"][i]))
    return dict(
        counts=counts,
        episodes=len(lengths),
        env_steps=env_steps,
        mean_episode_steps=float(np.mean(lengths)),
        mean_return=float(np.mean(returns)),
        cost_fuel_usd=float(np.mean(fuel)),
        cost_electricity_usd=float(np.mean(elec)),
        avg_jerk=float(np.mean(jerk)),
    )


def assert_same(py: dict, cli: dict):
    assert py["episodes"] == cli["episodes"]
    assert py["env_steps"] == cli["env_steps"]
    for k, v in py["counts"].items():
        assert v == cli["counts"][k], (k, py["counts"], cli["counts"])
    assert py["mean_episode_steps"] == pytest.approx(cli["mean_episode_steps"], rel=1e-12)
    # eval averages with Welford sums: the same values up to rounding.
    for k in ("mean_return", "cost_fuel_usd", "cost_electricity_usd", "avg_jerk"):
        assert py[k] == pytest.approx(cli[k], rel=1e-9, abs=1e-12), k


@pytest.mark.parametrize(
    "approach,policy,seed,envs",
    [
        ("co-opt", "constant:0", 1, 64),
        ("co-opt", "idm", 7, 40),
        ("seq-power", "constant:-1.5", 2, 33),
        ("seq-accel", "constant:1", 3, 50),
        ("co-opt", "random", 5, 48),
    ],
)
def test_builtin_policy_from_python_counts_what_eval_counts(batchsim_bin, approach, policy, seed, envs):
    k = 300
    cli = eval_json(
        batchsim_bin, "--policy", policy, "--approach", approach, "--seed", str(seed),
        "--envs", str(envs), "--episodes", str(k),
    )  # fmt: skip
    pol = batchsim.Policy.builtin(policy, approach=approach, seed=seed)
    env = batchsim.VectorEnv(num_envs=envs, approach=approach)
    py = python_eval(env, pol.act, k, seed)
    assert_same(py, cli)
    assert cli["counts"]["success"] + cli["counts"]["collision"] + cli["counts"]["stop"] > 0


@pytest.mark.parametrize("accel", ["0", "-4.5", "2"])
def test_constant_action_array_counts_what_eval_constant_counts(batchsim_bin, accel):
    """Under seq-accel `constant:A` is one constant action: a Python loop
    stepping with that one array (made once) counts what `eval` counts."""
    seed, envs, k = 4, 64, 256
    cli = eval_json(
        batchsim_bin, "--policy", f"constant:{accel}", "--approach", "seq-accel", "--seed", str(seed),
        "--envs", str(envs), "--episodes", str(k),
    )  # fmt: skip
    env = batchsim.VectorEnv(num_envs=envs, approach="seq-accel")
    obs, _ = env.reset(seed=seed)
    row = batchsim.Policy.builtin(f"constant:{accel}", approach="seq-accel").act(obs)
    assert np.all(row == row[0])  # the same action in every row
    actions = np.tile(row[0], (envs, 1))
    py = python_eval(env, lambda _obs: actions, k, seed)
    assert_same(py, cli)


def test_policy_act_equals_eval_of_the_checkpoint(batchsim_bin, tiny_run):
    seed, envs, k = 2, 32, 200
    cli = eval_json(batchsim_bin, "--checkpoint", str(tiny_run), "--seed", str(seed),
                    "--envs", str(envs), "--episodes", str(k))  # fmt: skip
    pol = batchsim.Policy.load(tiny_run)
    assert pol.approach == "co-opt" and pol.obs_dim == 12 and pol.act_dim == 2
    assert "checkpoint.safetensors" in pol.name
    # The run's config.toml, as eval uses it.
    env = batchsim.VectorEnv(num_envs=envs, config=tiny_run / "config.toml")
    assert env.config_toml == pol.config_toml
    seen = []

    def act(obs):
        a = pol.act(obs)
        seen.append(a)
        return a

    py = python_eval(env, act, k, seed)
    assert_same(py, cli)
    # One observation at a time gives the batch's rows, deterministically.
    obs = env.reset(seed=seed)[0].copy()
    batch = pol.act(obs)
    assert batch.shape == (envs, 2) and batch.dtype == np.float32
    assert np.all(np.abs(batch) <= 1.0)
    for i in range(envs):
        one = pol.act(obs[i])
        assert one.shape == (2,) and np.array_equal(one, batch[i])
    assert np.array_equal(pol.act(obs.astype(np.float64)), batch)
    assert np.array_equal(pol.act(obs), batch)
    # A trained actor is not a constant policy.
    assert np.std(np.concatenate(seen)[:, 0]) > 0


def test_policy_load_of_the_checkpoint_file_and_its_folder_agree(tiny_run):
    a = batchsim.Policy.load(tiny_run)
    b = batchsim.Policy.load(tiny_run / "checkpoint.safetensors")
    obs = batchsim.VectorEnv(num_envs=16, config=tiny_run / "config.toml").reset(seed=0)[0]
    assert np.array_equal(a.act(obs), b.act(obs))


@pytest.mark.parametrize(
    "sets,overrides",
    [
        (["phev.mass=-3"], {"phev.mass": -3}),
        (["run.init_soc_max=1.5"], {"run.init_soc_max": 1.5}),
        (["nosuch.key=1"], {"nosuch.key": 1}),
        (["reward.w_c=\"x\""], {"reward.w_c": "x"}),
        (["phev"], ["phev"]),
    ],
)
def test_config_errors_carry_the_command_lines_message(batchsim_bin, sets, overrides):
    args = [a for s in sets for a in ("--set", s)]
    res = run_cli(batchsim_bin, "config", *args, check=False)
    assert res.returncode == 2
    assert res.stderr.startswith("error: ")
    with pytest.raises(ValueError) as e:
        batchsim.VectorEnv(num_envs=2, overrides=overrides)
    # The command line prints `error: MESSAGE` and nothing else.
    assert res.stderr == f"error: {e.value}\n"


def test_config_dict_and_file_give_the_command_lines_config(batchsim_bin, tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text('[reward]\nw_gap = 0.0\n\n[run]\napproach = "seq-power"\n')
    cli = run_cli(batchsim_bin, "config", "--config", str(cfg), "--set", "reward.w_j=0.2").stdout
    from_file = batchsim.config_toml(config=cfg, overrides={"reward.w_j": 0.2})
    from_dict = batchsim.config_toml(
        config={"reward": {"w_gap": 0.0}, "run": {"approach": "seq-power"}}, overrides=["reward.w_j=0.2"]
    )
    assert from_file.strip() == cli.strip()
    assert from_dict.strip() == cli.strip()
    env = batchsim.VectorEnv(num_envs=2, config=cfg)
    assert env.approach == "seq-power" and env.single_action_space.shape == (1,)
    assert batchsim.VectorEnv(num_envs=2, config=cfg, approach="seq-accel").approach == "seq-accel"
