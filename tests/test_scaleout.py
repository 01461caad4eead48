"""Scale-out: evaluation backends (local, process pool, Ray) and the sharded VecEnv.

Ray tests share one small local Ray instance (2 CPUs) and are skipped when Ray is
not installed. Every backend must give the same records / rollouts for the same seeds.
"""
from __future__ import annotations

import re
import time

import numpy as np
import pytest

from f1tenth_h2h.envs.sharded_vec_env import ShardedVecEnv, ShardError, shard_scenarios, shard_sizes
from f1tenth_h2h.evaluation import evaluate
from f1tenth_h2h.evaluation.backends import EvaluationError, LocalBackend, make_backend
from f1tenth_h2h.scenarios import Scenario

TRACK = "procedural:3"


def scenarios(n: int = 8, duration: float = 1.0, track: str = TRACK) -> list[Scenario]:
    return [Scenario(track=track, s0=7.0 * i, delta_s0=3.0, r_opp=("left", "center", "right")[i % 3],
                     alpha_opp=0.4 + 0.1 * (i % 3), duration=duration, seed=i, scenario_id=f"{track}/{i}")
            for i in range(n)]


@pytest.fixture(scope="module")
def ray_instance():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def local_records():
    return evaluate("pure_pursuit", scenarios(), batch_size=3, progress=False).records


# ------------------------------------------------------------------ evaluation
def test_make_backend_names_and_default_rule():
    assert make_backend(None, workers=1).name == "local"
    assert make_backend(None, workers=3).name == "process" and make_backend(None, workers=3).workers == 3
    backend = LocalBackend()
    assert make_backend(backend) is backend
    with pytest.raises(ValueError, match=re.escape("backend must be one of ('local', 'process', 'ray')")):
        make_backend("dask")


def test_evaluate_process_backend_matches_local(local_records):
    assert len(local_records) == 8
    assert {r["outcome"] for r in local_records} <= {"overtake", "follow", "collision"}
    res = evaluate("pure_pursuit", scenarios(), backend="process", workers=2, batch_size=3, progress=False)
    assert res.records == local_records


def test_evaluate_ray_backend_matches_local(ray_instance, local_records):
    res = evaluate("pure_pursuit", scenarios(), backend="ray", batch_size=3, progress=False)
    assert res.records == local_records


@pytest.mark.parametrize("backend", ["local", "ray"])
def test_failing_chunk_is_reported_and_the_others_kept(request, backend, local_records):
    if backend == "ray":
        request.getfixturevalue("ray_instance")
    bad = scenarios(2, track="procedural:x")  # a chunk of its own (chunks never mix tracks)
    with pytest.raises(EvaluationError, match=re.escape("1 of 4 chunks raised")) as info:
        evaluate("pure_pursuit", scenarios() + bad, backend=backend, batch_size=3, progress=False)
    err = info.value
    assert err.failed == ["procedural:x/0", "procedural:x/1"]
    assert "bad procedural track name 'procedural:x'" in err.errors[0][1]
    assert err.result.records == local_records
    assert err.result.summary["episodes"] == 8


# ------------------------------------------------------------------ sharded env
def test_shard_split_covers_the_set_once_per_round():
    assert shard_sizes(10, 3) == [4, 3, 3]
    ids = list(range(12))
    parts = shard_scenarios(ids, [4, 4])
    assert parts == [[0, 1, 2, 3, 8, 9, 10, 11], [4, 5, 6, 7]]
    assert sorted(sum(parts, [])) == ids
    assert shard_scenarios([0, 1, 2], [2, 2]) == [[0, 1], [2, 0]]  # a short list repeats, as one env would
    assert shard_scenarios(None, [2, 2]) == [None, None]


def _rollout(env: ShardedVecEnv, steps: int = 40, seed: int = 5) -> list:
    env.seed(seed)
    out = [env.reset(), [dict(i) for i in env.reset_infos]]
    rng = np.random.default_rng(0)
    for _ in range(steps):
        actions = np.stack([rng.uniform(-0.4, 0.4, env.num_envs), rng.uniform(0.0, 9.0, env.num_envs)], axis=1)
        obs, rew, done, infos = env.step(actions)
        out += [obs, rew, done, [{k: v for k, v in i.items() if k != "terminal_observation"} for i in infos]]
        out += [i["terminal_observation"] for i in infos if "terminal_observation" in i]
    return out


def _assert_same(a: list, b: list) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b):
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and np.array_equal(x, y)
        else:
            assert x == y


ENV_ARGS = dict(n_envs=6, n_shards=2, scenarios=scenarios(8, duration=0.6))


@pytest.fixture(scope="module")
def local_rollout():
    env = ShardedVecEnv(TRACK, backend="local", **ENV_ARGS)
    yield _rollout(env)
    env.close()


@pytest.fixture(scope="module")
def process_env():
    """A process-backed env and the rollout it gave when fresh (scenario cycling goes on across resets)."""
    env = ShardedVecEnv(TRACK, backend="process", **ENV_ARGS)
    yield env, _rollout(env)
    env.close()


def test_sharded_process_rollout_equals_local_shards(process_env, local_rollout):
    env, rollout = process_env
    _assert_same(rollout, local_rollout)
    assert any(isinstance(x, list) and any("outcome" in i for i in x) for x in rollout), "episodes end and reset"
    assert env.observation_space.shape == (181,) and rollout[0].shape == (6, 181)


def test_sharded_ray_rollout_equals_process(ray_instance, process_env):
    env = ShardedVecEnv(TRACK, backend="ray", **ENV_ARGS)
    try:
        _assert_same(_rollout(env), process_env[1])
    finally:
        env.close()
    assert env.closed


def test_shard_exception_names_the_shard(process_env):
    process_env = process_env[0]
    with pytest.raises(ShardError, match=re.escape("shard 1 (worlds 3..5) failed in env_method")):
        process_env.env_method("no_such_method", indices=[4])
    assert process_env.get_attr("render_mode", indices=[0, 5]) == [None, None]  # still usable


def test_ppo_learns_a_few_steps_on_sharded_env(process_env):
    torch = pytest.importorskip("torch")
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    model = PPO("MlpPolicy", process_env[0], n_steps=16, batch_size=48, n_epochs=1, seed=0,
                policy_kwargs=dict(net_arch=[16]), device="cpu")
    model.learn(64)
    assert model.num_timesteps >= 64


def test_bad_arguments_raise_clearly():
    with pytest.raises(ValueError, match=re.escape("n_shards must be an integer in [1, n_envs=2], got 3")):
        ShardedVecEnv(TRACK, n_envs=2, n_shards=3, backend="local")
    with pytest.raises(ValueError, match=re.escape("backend must be one of ('process', 'ray', 'local')")):
        ShardedVecEnv(TRACK, n_envs=2, backend="threads")


def test_process_backend_kills_a_stuck_worker_and_records_its_scenarios_as_timeouts(local_records):
    from test_evaluation import Hanging  # a spawned worker imports it by this name too

    stuck = [Scenario(track=TRACK, s0=3.0, delta_s0=3.0, r_opp="center", alpha_opp=0.4, duration=1.0, seed=0,
                      scenario_id="stuck/0", opponent=f"{Hanging.__module__}:Hanging")]
    scs = stuck + scenarios()[:5]  # chunks: [stuck, 0, 1] and [2, 3, 4], one per worker
    start = time.monotonic()
    res = evaluate("pure_pursuit", scs, backend="process", workers=2, batch_size=3, progress=False,
                   opponent_step_timeout=0.2)  # killed once its call has run 2 × 0.2 + 1 s
    assert time.monotonic() - start < 300  # not the 600 s the opponent sleeps
    killed = res.records[:3]
    assert [r["scenario_id"] for r in killed] == ["stuck/0", f"{TRACK}/0", f"{TRACK}/1"]
    for r in killed:
        assert r["outcome"] == "opponent_fault" and r["opponent_fault"].startswith("timeout: an opponent call ran")
        assert "was killed" in r["opponent_fault"]
    assert res.records[3:] == local_records[2:5]
    assert res.summary["opponent_faults"] == 3
