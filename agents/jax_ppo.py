"""A compact PPO compiled end to end on JAX (PureJaxRL style) for the residual env.

One ``jax.jit`` program per PPO iteration: ``n_steps`` decisions of every copy
(:class:`uuv_marl.agents.jax_env.ResidualJaxEnv`, physics and base controller included) under the
Gaussian policy, reward normalization, generalized advantage estimation and ``n_epochs``
passes of clipped-surrogate updates over shuffled minibatches; no host round trip inside.

The algorithm is the one of Stable-Baselines3's ``PPO`` with ``MlpPolicy`` (so the training
YAML's hyperparameters mean the same): every vehicle of every copy is one sample sharing the
policy; separate tanh MLPs for the policy mean and the value (``net_arch`` hidden layers,
orthogonal initialization with gains √2 / 0.01 / 1), a state-independent log-std
(``log_std_init``); actions sampled unclipped (the env clips them); the reward scaled by the
running std of the discounted return (``normalize_reward``, VecNormalize's ``norm_reward``,
clipped to ±10); a truncated episode bootstraps with γ·V(final observation); advantages
normalized per minibatch (``normalize_advantage``); loss = clipped surrogate + ``vf_coef`` ×
MSE(value, return) − ``ent_coef`` × entropy; gradients clipped to ``max_grad_norm`` in global
norm, then Adam (β = 0.9, 0.999, ε = 1e-5, as SB3) at ``learning_rate``: both from optax
(:func:`optimizer`, PureJaxRL's chain). ``lr_schedule`` (not an SB3 argument): ``constant``
(default, SB3's), or ``linear`` / ``cosine`` decay to 0 over the run's iterations
(``total_timesteps``), the rate held within an iteration (as SB3's schedules and PureJaxRL's
``ANNEAL_LR``). optax's Adam equals the hand-written one this replaced to float32 rounding
(it divides by the bias corrections in another order), not bit for bit.

Critic (``critic``): ``local`` (default) — the value of each vehicle from its own
observation, as above (independent PPO with a shared policy: IPPO); ``central`` — MAPPO's
centralized critic: one value MLP reads the global state of the copy (the content of the
PettingZoo env's ``state()``, :meth:`uuv_marl.agents.jax_env.ResidualJaxEnv.global_state`) and
returns one value per vehicle (N outputs, as BenchMARL's MAPPO critic on a state). Its input
is normalized by the running mean and variance of the states seen in the rollouts, updated
with every decision's batch and clipped to ±10 (VecNormalize's ``norm_obs``: the state holds
absolute positions, tens of metres, next to velocities of a few m/s); the policy is the same
in both.

Policy (``policy``): ``mlp`` (default) — the tanh MLPs above on the whole observation;
``deepsets`` — the DeepSets network of :mod:`uuv_marl.agents.set_policy` (``set_arch``) for
the policy mean and, with separate weights, the local critic: invariant to the order of the
neighbour slots and defined for any number of them; the central critic stays the MLP of
``net_arch`` on the global state. The MLP path is the program it was before (the same
operations: tests/test_jax_trainer.py checks the parameters after an iteration bit for bit).

Observations (``normalize_observation``, off by default): the policy's and the local critic's
input is normalized the same way as the central critic's state, by the running mean and
variance of the learner observations of every decision, clipped to ±10 (VecNormalize's
``norm_obs``): from scratch the observation mixes position errors of tens of metres with
flags and velocities of a few m/s, which saturate a tanh layer. The statistics are saved with
the policy (``obs_mean``, ``obs_std`` of model.npz) and applied at evaluation.

Parameters are float32; the learner runs inside the env's x64 context, so every array here
is created with an explicit dtype.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from uuv_marl.agents.config import LR_SCHEDULES, POLICIES, SetArchSection
from uuv_marl.agents.jax_env import EnvCarry, ResidualJaxEnv
from uuv_marl.agents.networks import dense_layers, mlp  # noqa: F401  (re-exported: jax_ppo.mlp)

if TYPE_CHECKING:
    from uuv_marl.agents.set_policy import SetNet

#: PPO hyperparameters of the training YAML the JAX trainer implements, with SB3's defaults
DEFAULTS: dict[str, Any] = {
    "learning_rate": 3e-4, "n_steps": 2048, "batch_size": 64, "n_epochs": 10, "gamma": 0.99,
    "gae_lambda": 0.95, "clip_range": 0.2, "normalize_advantage": True, "ent_coef": 0.0,
    "vf_coef": 0.5, "max_grad_norm": 0.5, "lr_schedule": "constant",
}
ADAM_B1, ADAM_B2, ADAM_EPS = 0.9, 0.999, 1e-5  # torch.optim.Adam's betas, SB3's eps
RETURN_CLIP = 10.0  # VecNormalize's clip_reward
OBS_CLIP = 10.0  # VecNormalize's clip_obs (the central critic's input)
EPS = 1e-8  # VecNormalize's epsilon
CRITICS = ("local", "central")


@dataclass(frozen=True)
class PPOSettings:
    """The resolved hyperparameters (SB3 names, :data:`DEFAULTS` filled in)."""

    learning_rate: float
    n_steps: int
    batch_size: int
    n_epochs: int
    gamma: float
    gae_lambda: float
    clip_range: float
    normalize_advantage: bool
    ent_coef: float
    vf_coef: float
    max_grad_norm: float
    net_arch: tuple[int, ...]
    log_std_init: float
    normalize_reward: bool
    critic: str = "local"
    lr_schedule: str = "constant"
    policy: str = "mlp"
    set_arch: SetArchSection = SetArchSection()
    normalize_observation: bool = False

    @classmethod
    def of(cls, hyperparameters: Mapping[str, Any], net_arch: Sequence[int],
           log_std_init: float, normalize_reward: bool, critic: str = "local",
           policy: str = "mlp", set_arch: SetArchSection | None = None,
           normalize_observation: bool = False) -> PPOSettings:
        if critic not in CRITICS:
            raise ValueError(f"critic: got {critic!r}; allowed: one of {list(CRITICS)}")
        if policy not in POLICIES:
            raise ValueError(f"policy: got {policy!r}; allowed: one of {list(POLICIES)}")
        hp = dict(DEFAULTS, **hyperparameters)
        if hp["lr_schedule"] not in LR_SCHEDULES:
            raise ValueError(f"lr_schedule: got {hp['lr_schedule']!r}; allowed: one of "
                             f"{list(LR_SCHEDULES)}")
        return cls(net_arch=tuple(net_arch), log_std_init=float(log_std_init),
                   normalize_reward=bool(normalize_reward), critic=critic, policy=policy,
                   set_arch=set_arch or SetArchSection(),
                   normalize_observation=bool(normalize_observation), **hp)


class TrainState(NamedTuple):
    """Everything a PPO iteration carries (a pytree; saved whole in checkpoints).

    params: the network (:func:`init_params`); adam_m, adam_v: Adam moments like params;
    adam_t () int32 updates done (the optimizer's state: :meth:`PPO._adam` passes them to
    optax as ``mu``, ``nu`` and ``count``, so checkpoints keep their layout); rms (3,)
    float64 count, mean, var of the discounted return;
    ret (B·N,) float64 the running discounted return; env: the copies; key: the PRNG key
    (raw uint32 (2,)); state_rms (3, S) float64 count (every column), mean, var of the global
    state (the central critic's input normalization; None with the local critic); obs_rms
    (3, F') the same for the learner observation (None unless ``normalize_observation``).
    """

    params: dict[str, Any]
    adam_m: dict[str, Any]
    adam_v: dict[str, Any]
    adam_t: Any
    rms: Any
    ret: Any
    env: EnvCarry
    key: Any
    state_rms: Any = None
    obs_rms: Any = None


# ---------------------------------------------------------------------------- network
def layer_names(prefix: str, depth: int) -> list[str]:
    return [f"{prefix}{i}" for i in range(depth)]


def init_params(key: Any, obs_size: int, n_dof: int, s: PPOSettings,
                critic_shape: tuple[int, int] | None = None) -> dict[str, Any]:
    """Policy-mean and value MLPs: ``{pi0_w, pi0_b, ..., vf0_w, ..., log_std}`` float32,
    weights (in, out), orthogonal init (SB3's gains). ``critic_shape``: the value MLP's (input,
    output) sizes, default (obs_size, 1) (the central critic: (S, N))."""
    import jax
    import jax.numpy as jnp

    params: dict[str, Any] = {}
    keys = iter(jax.random.split(key, 2 * (len(s.net_arch) + 1)))
    vf_in, vf_out = (obs_size, 1) if critic_shape is None else critic_shape
    for net, in_size, out_size, out_gain in (("pi", obs_size, n_dof, 0.01),
                                             ("vf", vf_in, vf_out, 1.0)):
        params.update(dense_layers(keys, net, (in_size, *s.net_arch, out_size), out_gain))
    params["log_std"] = jnp.full((n_dof,), s.log_std_init, jnp.float32)
    return params


def init_set_params(key: Any, net: SetNet, n_dof: int, s: PPOSettings,
                    critic_shape: tuple[int, int] | None = None) -> dict[str, Any]:
    """A ``policy: deepsets`` network (:class:`uuv_marl.agents.set_policy.SetNet`): its actor
    and local critic, or with ``critic_shape`` (S, N) the central critic's MLP of
    ``net_arch`` (as :func:`init_params`), and ``log_std``; float32."""
    import jax
    import jax.numpy as jnp

    sets = len(net.arch.phi) + len(net.arch.rho) + 1
    central = 0 if critic_shape is None else len(s.net_arch) + 1
    keys = iter(jax.random.split(key, sets * (1 if central else 2) + central))
    params = net.init(keys, n_dof, critic=critic_shape is None)
    if critic_shape is not None:
        params.update(dense_layers(keys, "vf", (critic_shape[0], *s.net_arch,
                                                critic_shape[1]), 1.0))
    params["log_std"] = jnp.full((n_dof,), s.log_std_init, jnp.float32)
    return params


def forward(params: Mapping[str, Any], x: Any) -> tuple[Any, Any]:
    """(mean (M, D), value (M,)) of observation rows x (M, F) float32."""
    import jax.numpy as jnp

    return mlp(jnp, params, "pi", x), mlp(jnp, params, "vf", x)[:, 0]


def central_value(params: Mapping[str, Any], crit: Any, agent: Any) -> Any:
    """Values (M,) of the central critic: its N outputs at normalized states ``crit`` (M, S),
    the output of vehicle ``agent`` (M,) int32 for each row."""
    import jax.numpy as jnp

    values = mlp(jnp, params, "vf", crit)
    return jnp.take_along_axis(values, agent[:, None], axis=1)[:, 0]


def log_prob(mean: Any, log_std: Any, action: Any) -> Any:
    import jax.numpy as jnp

    z = (action - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z * z - log_std - 0.5 * math.log(2.0 * math.pi), axis=-1)


# ---------------------------------------------------------------------------- learner
def running_moments(rms: Any, x: Any) -> Any:
    """SB3's RunningMeanStd.update: ``rms`` (3, ...) count, mean and variance merged with the
    batch ``x`` (M, ...) (its mean and variance over the first axis)."""
    import jax.numpy as jnp

    count, mean, var = rms[0], rms[1], rms[2]
    b_mean, b_var, b_count = jnp.mean(x, axis=0), jnp.var(x, axis=0), x.shape[0]
    delta, total = b_mean - mean, count + b_count
    m2 = var * count + b_var * b_count + delta ** 2 * count * b_count / total
    return jnp.stack([total, mean + delta * b_count / total, m2 / total])


def optimizer(s: PPOSettings, iterations: int, per_iteration: int) -> Any:
    """The optax transformation of an update: gradients clipped to ``max_grad_norm`` in
    global norm, Adam at ``learning_rate`` under ``lr_schedule`` over ``iterations``
    iterations of ``per_iteration`` updates (the rate held within an iteration)."""
    import optax

    return optax.chain(optax.clip_by_global_norm(s.max_grad_norm),
                       optax.adam(learning_rate(s, iterations, per_iteration), b1=ADAM_B1,
                                  b2=ADAM_B2, eps=ADAM_EPS))


def learning_rate(s: PPOSettings, iterations: int, per_iteration: int) -> Any:
    """``learning_rate`` (constant) or the optax schedule of ``lr_schedule``: a function of
    the update count, decaying to 0 over ``iterations`` iterations, held within each."""
    if s.lr_schedule == "constant":
        return s.learning_rate
    import jax.numpy as jnp
    import optax

    span = max(int(iterations), 1)
    curve = (optax.linear_schedule(s.learning_rate, 0.0, span) if s.lr_schedule == "linear"
             else optax.cosine_decay_schedule(s.learning_rate, span))

    def rate(count: Any) -> Any:  # float32 inside the x64 context too
        return jnp.asarray(curve(count // per_iteration), jnp.float32)

    return rate


class PPO:
    """The compiled learner for ``env`` (module docstring).

    ``init(seed)`` makes a :class:`TrainState`; ``iteration(state)`` (one jitted program)
    returns the next state and a dict of scalar metrics; ``samples`` decisions × vehicles per
    iteration (the timesteps SB3 counts). ``total_timesteps``: the run's budget, the horizon
    of a decaying ``lr_schedule`` (ceil(total_timesteps / samples) iterations; None: one).
    """

    def __init__(self, env: ResidualJaxEnv, settings: PPOSettings, seed: int,
                 devices: int = 1, total_timesteps: int | None = None) -> None:
        import jax

        self.env, self.s, self.seed = env, settings, int(seed)
        self.central = settings.critic == "central"
        self.net: SetNet | None = None  # the deepsets network; None: the MLPs
        if settings.policy == "deepsets":
            from uuv_marl.agents.set_policy import SetLayout, SetNet
            self.net = SetNet(SetLayout.of(env.sim.layout, env.obs_size), settings.set_arch)
        if self.central and not env.central:
            raise ValueError("critic: got 'central'; allowed with an env made with "
                             "central=True (it tracks the final global states)")
        self.rows = env.batch * env.n_agents
        self.samples = settings.n_steps * self.rows
        if self.samples % settings.batch_size:
            raise ValueError(f"batch_size: got {settings.batch_size}; allowed: a divisor of "
                             f"n_steps x copies x n_vehicles = {self.samples}")
        self.devices = int(devices)
        if self.devices > len(jax.devices()):
            raise ValueError(f"devices: got {devices}; allowed: at most the "
                             f"{len(jax.devices())} JAX devices of this process (on a CPU set "
                             f"XLA_FLAGS=--xla_force_host_platform_device_count={devices} "
                             "before JAX starts; scripts/train_residual.py does)")
        if env.batch % self.devices:
            raise ValueError(f"devices: got {devices}; allowed: a divisor of the {env.batch} "
                             "copies")
        self.iterations = (1 if total_timesteps is None
                           else max(-(-int(total_timesteps) // self.samples), 1))
        self.tx = optimizer(settings, self.iterations,
                            settings.n_epochs * (self.samples // settings.batch_size))
        self.iteration = jax.jit(self._iteration, donate_argnums=(0,))

    def place(self, state: TrainState) -> TrainState:
        """Put ``state`` on the devices: with ``devices`` > 1 the copies (and their rows of
        the return statistics) split over them, everything else replicated; else committed to
        the first device. One buffer per leaf (the iteration donates them)."""
        import jax
        import jax.numpy as jnp
        from jax.sharding import Mesh, NamedSharding, PartitionSpec

        from uuv_marl.core import backend
        if self.devices == 1:
            return jax.tree_util.tree_map(jnp.copy, backend.commit(self.env.xp, state))
        mesh = Mesh(np.array(jax.devices()[:self.devices]), ("copies",))

        def put(x: Any, axis: int | None) -> Any:
            spec: list[str | None] = [None] * np.ndim(x)
            if axis is not None:
                spec[axis] = "copies"
            return jax.device_put(jnp.array(x, copy=True), NamedSharding(mesh,
                                                                         PartitionSpec(*spec)))

        def tree(t: Any, axis: int | None) -> Any:
            return jax.tree_util.tree_map(lambda x: put(x, axis), t)

        env = state.env
        env = EnvCarry(tree(env.state, -1), put(env.obs, -1), tree(env.cstates, 0),
                       put(env.base, -1), put(env.est, -1), put(env.counts, None))
        return TrainState(tree(state.params, None), tree(state.adam_m, None),
                          tree(state.adam_v, None), put(state.adam_t, None),
                          put(state.rms, None), put(state.ret, 0), env, put(state.key, None),
                          tree(state.state_rms, None), tree(state.obs_rms, None))

    def init(self) -> TrainState:
        """The state at the start of training for ``seed`` (env copies seeded by it too)."""
        import jax
        import jax.numpy as jnp

        from uuv_marl.core import backend
        with backend.x64(self.env.xp):
            key, sub = jax.random.split(jax.random.PRNGKey(self.seed))
            shape = (self.env.state_size, self.env.n_agents) if self.central else None
            if self.net is None:
                params = init_params(sub, self.env.obs_size, self.env.n_dof, self.s, shape)
            else:
                params = init_set_params(sub, self.net, self.env.n_dof, self.s, shape)
            def zeros() -> dict[str, Any]:  # two trees: the state is donated buffer by buffer
                return jax.tree_util.tree_map(jnp.zeros_like, params)

            def moments(size: int) -> Any:  # VecNormalize's RunningMeanStd: 1e-4, 0, 1
                return jnp.stack([jnp.full((size,), 1e-4, jnp.float64),
                                  jnp.zeros((size,), jnp.float64),
                                  jnp.ones((size,), jnp.float64)])

            state_rms = moments(self.env.state_size) if self.central else None
            obs_rms = moments(self.env.obs_size) if self.s.normalize_observation else None
            state = TrainState(params, zeros(), zeros(), jnp.zeros((), jnp.int32),
                               jnp.array([1e-4, 0.0, 1.0], jnp.float64),
                               jnp.zeros((self.rows,), jnp.float64), self.env.reset(self.seed),
                               key, state_rms, obs_rms)
            return self.place(state)

    # ------------------------------------------------------------------ networks
    def _mean(self, params: Mapping[str, Any], obs: Any) -> Any:
        """The action means (M, D) of observation rows (M, F)."""
        import jax.numpy as jnp

        if self.net is None:
            return mlp(jnp, params, "pi", obs)
        return self.net.apply(jnp, params, "pi", obs)

    def _forward(self, params: Mapping[str, Any], obs: Any) -> tuple[Any, Any]:
        """(mean (M, D), value (M,)) of the local critic: :func:`forward` of the MLPs."""
        import jax.numpy as jnp

        if self.net is None:
            return forward(params, obs)
        return self._mean(params, obs), self.net.apply(jnp, params, "vf", obs)[:, 0]

    # ------------------------------------------------------------------ rollout
    def _normalize(self, rms: Any, ret: Any, reward: Any, done: Any) -> tuple[Any, Any, Any]:
        """VecNormalize's reward scaling: update the return statistics, scale, clip."""
        import jax.numpy as jnp

        ret = ret * self.s.gamma + reward
        rms = running_moments(rms, ret)
        scaled = jnp.clip(reward / jnp.sqrt(rms[2] + EPS), -RETURN_CLIP, RETURN_CLIP)
        return rms, jnp.where(done, 0.0, ret), scaled

    @staticmethod
    def _normalize_state(srms: Any, state: Any) -> Any:
        """The central critic's input: ``state`` (B, S) scaled by the running statistics."""
        import jax.numpy as jnp

        scaled = (state - srms[1]) / jnp.sqrt(srms[2] + EPS)
        return jnp.clip(scaled, -OBS_CLIP, OBS_CLIP).astype(jnp.float32)

    def _learner_obs(self, orms: Any, obs: Any) -> Any:
        """Observation rows (M, F') as the networks read them: scaled by the running
        statistics ``orms`` with ``normalize_observation``, else as they are."""
        return obs if orms is None else self._normalize_state(orms, obs)

    def _copy_values(self, params: Mapping[str, Any], crit: Any) -> Any:
        """Central values (B·N,) of normalized states (B, S), vehicle-minor as the rows."""
        return mlp(self.env.jnp, params, "vf", crit).reshape(self.rows)

    def _rollout(self, st: TrainState) -> tuple[TrainState, tuple[Any, ...], Any]:
        import jax
        import jax.numpy as jnp

        env, s, d = self.env, self.s, self.env.n_dof
        rows = self.rows

        def decision(c: tuple[Any, ...], _: Any) -> tuple[tuple[Any, ...], tuple[Any, ...]]:
            carry, rms, ret, key, srms, orms = c
            key, sub = jax.random.split(key)
            obs = env.observe(carry).reshape(rows, -1)
            if orms is not None:
                orms = running_moments(orms, obs.astype(jnp.float64))
                obs = self._learner_obs(orms, obs)
            crit = None
            if self.central:
                srms = running_moments(srms, env.global_state(carry).astype(jnp.float64))
                crit = self._normalize_state(srms, env.global_state(carry))
                mean = self._mean(st.params, obs)
                value = self._copy_values(st.params, crit)
            else:
                mean, value = self._forward(st.params, obs)
            std = jnp.exp(st.params["log_std"])
            action = mean + std * jax.random.normal(sub, mean.shape, jnp.float32)
            logp = log_prob(mean, st.params["log_std"], action)
            carry, out = env.decide(carry, action.reshape(env.batch, env.n_agents, d))
            reward = out.reward.reshape(rows).astype(jnp.float64)
            done = jnp.repeat(out.done, env.n_agents)
            if s.normalize_reward:
                rms, ret, reward = self._normalize(rms, ret, reward, done)
            trunc = jnp.repeat(out.truncated, env.n_agents)
            if self.central:
                final_value = self._copy_values(
                    st.params, self._normalize_state(srms, out.final_state))
            else:
                final_value = self._forward(
                    st.params, self._learner_obs(orms, out.final_obs.reshape(rows, -1)))[1]
            reward = reward.astype(jnp.float32) + jnp.where(trunc, s.gamma * final_value, 0.0)
            raw = out.reward.mean()
            return (carry, rms, ret, key, srms, orms), (obs, action, logp, value, reward, done,
                                                        raw, crit)

        (carry, rms, ret, key, srms, orms), batch = jax.lax.scan(
            decision, (st.env, st.rms, st.ret, st.key, st.state_rms, st.obs_rms), None,
            length=s.n_steps)
        if self.central:
            last_value = self._copy_values(
                st.params, self._normalize_state(srms, env.global_state(carry)))
        else:
            last_value = self._forward(
                st.params, self._learner_obs(orms, env.observe(carry).reshape(rows, -1)))[1]
        return (st._replace(env=carry, rms=rms, ret=ret, key=key, state_rms=srms, obs_rms=orms),
                batch, last_value)

    def _gae(self, value: Any, reward: Any, done: Any, last_value: Any) -> tuple[Any, Any]:
        """Advantages and returns (T, M) as SB3's RolloutBuffer.compute_returns_and_advantage."""
        import jax
        import jax.numpy as jnp

        s = self.s
        nxt_values = jnp.concatenate([value[1:], last_value[None]], axis=0)

        def back(adv: Any, x: tuple[Any, ...]) -> tuple[Any, Any]:
            r, v, v_next, dn = x
            live = 1.0 - dn.astype(jnp.float32)
            delta = r + s.gamma * v_next * live - v
            adv = delta + s.gamma * s.gae_lambda * live * adv
            return adv, adv

        _, adv = jax.lax.scan(back, jnp.zeros_like(last_value),
                              (reward, value, nxt_values, done), reverse=True)
        return adv, adv + value

    # ------------------------------------------------------------------ update
    def _loss(self, params: dict[str, Any], mb: tuple[Any, ...]) -> tuple[Any, dict[str, Any]]:
        import jax.numpy as jnp

        s = self.s
        obs, action, old_logp, adv, ret = mb[:5]
        if self.central:  # mb[5:]: each row's normalized state (M, S) and vehicle (M,)
            mean = self._mean(params, obs)
            value = central_value(params, mb[5], mb[6])
        else:
            mean, value = self._forward(params, obs)
        logp = log_prob(mean, params["log_std"], action)
        if s.normalize_advantage:
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        ratio = jnp.exp(logp - old_logp)
        pg = -jnp.mean(jnp.minimum(adv * ratio,
                                   adv * jnp.clip(ratio, 1 - s.clip_range, 1 + s.clip_range)))
        vf = jnp.mean((ret - value) ** 2)
        entropy = jnp.sum(params["log_std"]) + 0.5 * mean.shape[-1] * (1 + math.log(2 * math.pi))
        loss = pg + s.vf_coef * vf - s.ent_coef * entropy
        log_ratio = logp - old_logp
        metrics = {"policy_gradient_loss": pg, "value_loss": vf, "entropy": entropy,
                   "approx_kl": jnp.mean(ratio - 1 - log_ratio),
                   "clip_fraction": jnp.mean((jnp.abs(ratio - 1) > s.clip_range
                                              ).astype(jnp.float32))}
        return loss, metrics

    def _adam(self, st: TrainState, grads: dict[str, Any]) -> TrainState:
        """One update of :attr:`tx` (clip, Adam, schedule), its state kept in ``adam_*``."""
        import optax

        opt = optax.tree_utils.tree_set(self.tx.init(st.params), count=st.adam_t,
                                        mu=st.adam_m, nu=st.adam_v)
        updates, opt = self.tx.update(grads, opt, st.params)
        return st._replace(params=optax.apply_updates(st.params, updates),
                           adam_m=optax.tree_utils.tree_get(opt, "mu"),
                           adam_v=optax.tree_utils.tree_get(opt, "nu"), adam_t=st.adam_t + 1)

    def _iteration(self, st: TrainState) -> tuple[TrainState, dict[str, Any]]:
        import jax
        import jax.numpy as jnp

        s = self.s
        st, (obs, action, logp, value, reward, done, raw, crit), last_value = self._rollout(st)
        adv, ret = self._gae(value, reward, done, last_value)
        flat = tuple(x.reshape((self.samples,) + x.shape[2:])
                     for x in (obs, action, logp, adv, ret))
        n_mb = self.samples // s.batch_size
        grad = jax.grad(self._loss, has_aux=True)
        n = self.env.n_agents
        states = None if crit is None else crit.reshape((-1, crit.shape[-1]))  # (T·B, S)

        def rows_of(idx: Any) -> tuple[Any, ...]:
            """The minibatch at sample indices ``idx``: sample k is vehicle k % N of copy
            k // N (of the flattened decisions × copies), whose state is row k // N."""
            mb = tuple(x[idx] for x in flat)
            if states is None:
                return mb
            return (*mb, states[idx // n], (idx % n).astype(jnp.int32))

        def minibatch(st: TrainState, idx: Any) -> tuple[TrainState, dict[str, Any]]:
            grads, metrics = grad(st.params, rows_of(idx))
            return self._adam(st, grads), metrics

        def epoch(st: TrainState, _: Any) -> tuple[TrainState, dict[str, Any]]:
            key, sub = jax.random.split(st.key)
            perm = jax.random.permutation(sub, self.samples).reshape(n_mb, s.batch_size)
            return jax.lax.scan(minibatch, st._replace(key=key), perm)

        st, metrics = jax.lax.scan(epoch, st, None, length=s.n_epochs)
        out = {k: jnp.mean(v) for k, v in metrics.items()}
        var_y = jnp.var(ret)
        out["explained_variance"] = 1 - jnp.var(ret - value) / jnp.where(var_y > 0, var_y, 1.0)
        out["std"] = jnp.mean(jnp.exp(st.params["log_std"]))
        out["reward_per_decision"] = jnp.mean(raw)
        return st, out
