"""trainer: jax (uuv_marl.agents.jax_env / jax_ppo / jax_train / jax_policy), kept short.

- a zero residual is the compiled closed loop of the law, bit for bit, across an autoreset;
- a nonzero residual gives the decisions of the numpy ResidualVectorEnv (held residual,
  summed rewards, augmented observation, final observation at an episode end);
- a tiny run writes the run directory, the saved policy evaluates through the SB3 path,
  a resumed run has the uninterrupted run's parameters bit for bit (also one killed inside
  a checkpoint write), the same seed the same parameters and another seed others;
- config errors name the field;
- the MLP path is what it was before ``algorithm.policy: deepsets``: one PPO iteration gives
  the same parameters bit for bit (their sha256, recorded at commit 4a6a525 with jax 0.10.2).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

jax = pytest.importorskip("jax")

from kills import Killed, killed_at  # noqa: E402
from tiny_runs import tiny_jax  # noqa: E402

from uuv_marl import load_config  # noqa: E402
from uuv_marl.agents.config import load_train_config, with_overrides  # noqa: E402
from uuv_marl.agents.evaluate import compare, load_model  # noqa: E402
from uuv_marl.agents.jax_env import ResidualJaxEnv  # noqa: E402
from uuv_marl.agents.jax_train import make_learner, save_checkpoint, train_jax  # noqa: E402
from uuv_marl.agents.runs import EVAL_FIELDS, read_csv_rows  # noqa: E402
from uuv_marl.baselines.compiled import ClosedLoop  # noqa: E402
from uuv_marl.baselines.controllers import FormationController  # noqa: E402
from uuv_marl.baselines.evaluation import EvalSettings  # noqa: E402
from uuv_marl.core import backend  # noqa: E402
from uuv_marl.errors import ArtifactError, ConfigError  # noqa: E402
from uuv_marl.residual import ResidualVectorEnv  # noqa: E402
from uuv_marl.vector import FormationVectorEnv  # noqa: E402

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "residual_ppo_jax.yaml"


def _leaves(tree: object) -> list[np.ndarray]:
    return [np.asarray(x) for x in jax.tree_util.tree_leaves(tree)]


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_zero_residual_is_the_closed_loop_bit_for_bit(dtype: str) -> None:
    cfg = load_config("challenge_current", max_cycles=10)  # an autoreset inside decision 2
    env = ResidualJaxEnv(cfg, "smdo_apf", alpha=0.5, augment=True, action_repeat=4, batch=4,
                         dtype=dtype)
    loop = ClosedLoop(cfg, "smdo_apf", batch=4, backend_name="jax", dtype=dtype)
    with backend.x64(env.xp):
        carry = env.reset(7)
        zero = jax.numpy.zeros((4, cfg.n_vehicles, cfg.n_dof), jax.numpy.float32)
        decide = jax.jit(env.decide)
        for _ in range(3):
            carry, out = decide(carry, zero)
        ref = loop.run(loop.reset(7), 12)
    for got, want in zip(_leaves(carry.state), _leaves(ref[0]), strict=True):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(np.asarray(carry.state.episode), 1)  # it crossed a reset
    assert np.asarray(carry.counts)[1:].tolist() == [4, 48]  # episodes, physics steps


def test_decisions_equal_the_numpy_residual_env() -> None:
    """Same residual on both: rewards summed over the repeat, the augmented observation and
    the final observation of an ended episode (ndo_apf: smooth, so the backends agree)."""
    cfg = load_config("challenge_current", max_cycles=8)
    b, n, d, k = 3, cfg.n_vehicles, cfg.n_dof, 4
    env = ResidualJaxEnv(cfg, "ndo_apf", 0.5, True, k, b, "float64")
    ref = ResidualVectorEnv(FormationVectorEnv(cfg, b), FormationController(cfg, "ndo_apf"),
                            alpha=0.5, augment=True, action_repeat=k)
    rng = np.random.default_rng(0)
    with backend.x64(env.xp):
        carry = env.reset(11)
        obs_ref, _ = ref.reset(seed=11)
        np.testing.assert_allclose(np.asarray(env.observe(carry)), obs_ref, atol=1e-5)
        decide = jax.jit(env.decide)
        for step in range(3):
            residual = rng.uniform(-1.5, 1.5, (b, n, d)).astype(np.float32)
            carry, out = decide(carry, residual)
            obs_ref, rew_ref, _, trunc_ref, info = ref.step(residual)
            np.testing.assert_allclose(np.asarray(out.reward), rew_ref, rtol=1e-9, atol=1e-9)
            np.testing.assert_array_equal(np.asarray(out.truncated), trunc_ref)
            np.testing.assert_allclose(np.asarray(env.observe(carry)), obs_ref, atol=1e-5)
            if step == 1:  # max_cycles 8 = 2 decisions: every copy ended here
                assert trunc_ref.all()
                np.testing.assert_allclose(np.asarray(out.final_obs),
                                           info["final_observation"], atol=1e-5)


def _tiny(run_dir: Path, total: int, seed: int = 0) -> object:
    return tiny_jax(load_train_config(CONFIG), run_dir, total,
                    {"config": "challenge_current", "overrides": {"max_cycles": 100}},
                    copies=4, n_steps=5, batch_size=40, every=80, episodes=4, after=0.5,
                    seed=seed)


def test_tiny_run_writes_resumes_and_is_deterministic(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    # samples per iteration: 5 decisions x 4 copies x 4 vehicles = 80
    straight = train_jax(_tiny(tmp_path / "a", 160))
    run = tmp_path / "a"
    for name in ("config.yaml", "scenario.yaml", "baseline.json", "eval.csv", "model.npz",
                 "model.json", "checkpoints/latest.npz", "checkpoints/latest.json",
                 "checkpoints/previous.npz"):
        assert (run / name).is_file(), name
    assert not list(run.rglob("*.tmp"))
    rows = read_csv_rows(run / "eval.csv")
    assert [int(r["timesteps"]) for r in rows] == [80, 160]
    assert tuple(rows[0]) == EVAL_FIELDS
    assert json.loads((run / "checkpoints/latest.json").read_text())["train_physics_steps"] \
        == 2 * 5 * 4 * 20
    assert load_train_config(run / "config.yaml") == _tiny(run, 160)
    # the saved policy evaluates through the SB3 trainer's path, and beats nothing by luck:
    # its residual differs from zero, so its scores differ from the baseline's
    cfg = _tiny(run, 160)
    policy = load_model(run / "model.npz", cfg)
    scores = compare(cfg, policy, EvalSettings(episodes=4, seed=5, after=0.5))
    assert np.isfinite(scores["residual"]["mean_formation_error"]).all()
    assert not np.array_equal(scores["residual"]["iae_formation"],
                              scores["baseline"]["iae_formation"])
    # half the budget, then --resume: the same parameters, bit for bit, also when the run
    # was killed inside its next checkpoint write (latest.npz replaced, not yet its JSON):
    # --resume takes previous.npz by itself
    train_jax(_tiny(tmp_path / "b", 80))
    ck, whole = tmp_path / "b" / "checkpoints", tmp_path / "whole"
    shutil.copytree(ck, whole)
    with killed_at(monkeypatch, None) as made:  # the calls of a whole write, to pick one
        save_checkpoint(straight.state, whole, 160, 1.0)
    replaces = [i for i, call in enumerate(made) if call == "replace"]
    assert len(replaces) == 4  # previous.npz, previous.json, then latest.npz, latest.json
    with killed_at(monkeypatch, replaces[2] + 1), contextlib.suppress(Killed):
        save_checkpoint(straight.state, ck, 160, 1.0)
    assert (ck / "latest.npz").read_bytes() == (whole / "latest.npz").read_bytes()
    assert json.loads((ck / "latest.json").read_text())["timesteps"] == 80
    # ... and from where the folder was moved to (its config.yaml then says where it is)
    moved = tmp_path / "moved"
    shutil.move(tmp_path / "b", moved)
    resumed = train_jax(_tiny(moved, 160), resume=True)
    assert f"resuming from {moved / 'checkpoints' / 'previous.npz'} (80 timesteps)" \
        in capsys.readouterr().err
    assert resumed.num_timesteps == 160
    for key, value in straight.policy.params.items():
        np.testing.assert_array_equal(resumed.policy.params[key], value, err_msg=key)
    assert [r["timesteps"] for r in read_csv_rows(moved / "eval.csv")] == ["80", "160"]
    assert load_train_config(moved / "config.yaml").logging.run_dir == str(moved)
    # the seed decides the initial parameters (and the copies' streams): another seed, others
    from uuv_marl.agents.jax_ppo import PPOSettings, init_params
    s = PPOSettings.of({}, (8,), -1.0, True)
    first, again, other = (np.asarray(init_params(jax.random.PRNGKey(k), 5, 2, s)["pi0_w"])
                           for k in (0, 0, 1))
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, other)
    # with no complete checkpoint left, the error names each damaged file
    ck = moved / "checkpoints"
    (ck / "latest.npz").write_bytes(b"not an npz")
    (ck / "previous.npz").write_bytes(b"not an npz either")
    with pytest.raises(ArtifactError, match="latest: latest.npz.*previous: previous.npz"):
        train_jax(_tiny(moved, 240), resume=True)


@pytest.mark.parametrize(("setting", "field"), [
    ({"trainer": "tf"}, "trainer"),
    ({"jax": {"dtype": "float16"}}, "jax.dtype"),
    ({"jax": {"dtype": "float32", "platform": "gpu"}}, "config.jax.platform"),
    ({"jax": {"devices": 0}}, "jax.devices"),
    ({"algorithm": {"name": "sac"}}, "algorithm.name"),
    ({"algorithm": {"hyperparameters": {"use_sde": True}}}, "algorithm.hyperparameters.use_sde"),
    ({"algorithm": {"hyperparameters": {"n_steps": 16, "batch_size": 3000}}},
     "algorithm.hyperparameters.batch_size"),
    ({"residual": {"safety_filter": True}}, "residual.safety_filter"),
])
def test_config_errors_name_the_field(setting: dict, field: str) -> None:
    cfg = load_train_config(CONFIG)
    with pytest.raises(ConfigError) as info:
        with_overrides(cfg, **setting)
    assert info.value.field == field


def test_more_devices_than_the_process_has_is_refused() -> None:
    from uuv_marl.agents.jax_train import make_learner

    cfg = with_overrides(load_train_config(CONFIG), jax={"devices": len(jax.devices()) + 1},
                         algorithm={"copies": 64 * (len(jax.devices()) + 1)})
    with pytest.raises(ConfigError, match="xla_force_host_platform_device_count") as info:
        make_learner(cfg)
    assert info.value.field == "jax.devices"
    with pytest.raises(ConfigError) as info:
        with_overrides(cfg, algorithm={"copies": 64 * (len(jax.devices()) + 1) + 1})
    assert info.value.field == "algorithm.copies"


def test_a_model_of_another_config_is_refused(tmp_path: Path) -> None:
    from uuv_marl.agents.jax_policy import save_policy

    cfg = load_train_config(CONFIG)
    params = {"pi0_w": np.zeros((7, 2)), "pi0_b": np.zeros(2), "pi1_w": np.zeros((2, 3)),
              "pi1_b": np.zeros(3), "vf0_w": np.zeros((7, 2)), "vf0_b": np.zeros(2),
              "vf1_w": np.zeros((2, 1)), "vf1_b": np.zeros(1), "log_std": np.zeros(3)}
    save_policy(tmp_path / "m.npz", params, np.zeros(7), np.ones(7), 0, (2,))
    with pytest.raises(ConfigError, match="observation space"):
        load_model(tmp_path / "m.npz", cfg)
    (tmp_path / "m.json").write_text("{}")
    with pytest.raises(ArtifactError, match="m.json"):
        load_model(tmp_path / "m.npz", cfg)


#: sha256 of the parameters after one iteration of :func:`_mlp_config` (critic: (variant,
#: digest)), per CPU: XLA compiles float32 code for the CPU it runs on, so the bits depend on
#: it (the same commit gave other digests on two x86-64 CPUs). Keyed by the flag digest of
#: :func:`uuv_marl.agents.grid.cpu_flags`; EARLIER_DIGESTS were recorded (before deepsets) on a
#: machine whose flags were not recorded.
MLP_DIGESTS = {
    "e9d92046": {  # AMD EPYC, 2 cores, jaxlib 0.10.2 (recorded at 0851410; same at 5f73a7f)
        "local": ("smdo_apf", "15bd84410570dcdceec6b60c9a4f44e1a9a4fde568ef3cccff891b600e3d1ff7"),
        "central": (None, "ec60ba45a40473bc922ccca4012aabb6c23dc3c4b1f9aaff15ebc4bda4efa110"),
    },
}
EARLIER_DIGESTS = {
    "local": ("smdo_apf", "ee6d8594c99464db0b61f1e533d5821d49f9df15b005f220e44253a9ea21ddc4"),
    "central": (None, "27f399ada68b884210c2c4d9b1d2b8694eef530aebf89187aba6cf226e04d9a7"),
}
MLP_JAX = "0.10.2"  # the jax (and jaxlib, XLA) of the digests: bits depend on the compiler


def _mlp_config(critic: str, variant: str | None) -> Any:
    cfg = tiny_jax(load_train_config(CONFIG), Path("unused"), 80,
                   {"config": "challenge_current", "overrides": {"max_cycles": 40}},
                   copies=4, n_steps=5, batch_size=40, every=0, episodes=4, after=0.1,
                   critic=critic, net_arch=[16, 16])
    return with_overrides(cfg, residual={"action_repeat": 4, "variant": variant,
                                         "augment": variant is not None})


def _digest(params: dict[str, Any]) -> str:
    h = hashlib.sha256()
    for key in sorted(params):
        h.update(key.encode())
        h.update(np.asarray(params[key], np.float32).tobytes())
    return h.hexdigest()


@pytest.mark.parametrize("critic", sorted(EARLIER_DIGESTS))
def test_an_mlp_iteration_is_bit_for_bit_what_it_was(critic: str) -> None:
    """On a CPU with recorded digests, one iteration gives the recorded bits; on another CPU
    it is skipped (naming the machine), unless it gives the earlier machine's bits."""
    from uuv_marl.agents.grid import cpu_flags, machine

    if jax.__version__ != MLP_JAX:
        pytest.skip(f"the digests are of jax {MLP_JAX}; this is {jax.__version__}")
    here, flags = machine(), cpu_flags()
    variant, want = MLP_DIGESTS.get(flags, EARLIER_DIGESTS)[critic]
    ppo = make_learner(_mlp_config(critic, variant))
    assert ppo.net is None
    with backend.x64(ppo.env.xp):
        state, _ = ppo.iteration(ppo.init())
    got = _digest(state.params)
    if flags not in MLP_DIGESTS and got != want:
        pytest.skip(f"no digest recorded for this CPU ({here}): got {got}; add it to "
                    "MLP_DIGESTS under its flag digest")
    assert got == want
