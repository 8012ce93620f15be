"""A DeepSets network over the neighbour slots: one policy for any fleet size.

A vehicle's learner observation (:class:`uuv_marl.agents.jax_env.ResidualJaxEnv`) is the
env observation — the head (own state, leader and obstacle fields) then K slots of equal
size, one per other vehicle (:mod:`uuv_marl.obs`) — followed by the tail ``augment`` appends
(base action and disturbance estimate). ``policy: deepsets`` (:class:`uuv_marl.agents.
config.AlgorithmSection`) reads it as a vehicle and a set of slots::

    own    = [head, tail]                                  (H + T,)
    f_k    = phi(slot_k)           for every slot k        (P,)   shared weights, tanh
    valid  = max(link_k, near_k)                           the slot's flags (obs.SLOT)
    pooled = sum_k valid_k f_k / max(sum_k valid_k, 1)     masked mean (0 with no valid slot)
             (pool mean_sum: [that mean, sum_k valid_k f_k])
    out    = rho([own, pooled])                            tanh hidden layers, linear output

A slot is valid when it holds a linked vehicle (``link``: a_ij = 1) or one within sensing
range (``near``); every other entry of an invalid slot is zero (:mod:`uuv_marl.obs`), so it
carries nothing, but phi(0) is not zero: the mask keeps such slots (e.g. the far vehicles of
a large fleet observed with K = N - 1) out of the pool. The output is therefore invariant to
any permutation of the slots and defined for any K, K = 0 included: a policy trained with K
slots runs unchanged on an observation with K' (another fleet size or
``observation.max_neighbors``), as long as the head, the slot and the tail hold the same
fields (:class:`SetLayout`).

The network ``net`` (``"pi"``: the action mean, ``"vf"``: the local critic's value, with
separate weights) has the parameters ``phi_<net>{i}_w`` / ``_b`` and ``rho_<net>{i}_w`` /
``_b`` ((in, out) weights, as :func:`uuv_marl.agents.jax_ppo.mlp`); every function takes the
array namespace (numpy for the saved policy, jax.numpy in training), so the two forwards are
one code.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any

from uuv_marl.agents.config import SetArchSection
from uuv_marl.agents.networks import dense_layers, mlp
from uuv_marl.obs import SLOT, ObsLayout

#: the slot fields whose maximum is the slot's validity (1: a vehicle it says something of)
FLAG_FIELDS = ("link", "near")


@dataclass(frozen=True)
class SetLayout:
    """Where the parts of a learner observation are: ``head`` entries, then slots of
    ``slot`` entries each, then ``tail`` entries; ``flags``: the offsets within a slot of
    :data:`FLAG_FIELDS`. The number of slots is free: ``(width - head - tail) / slot``."""

    head: int
    slot: int
    tail: int
    flags: tuple[int, ...]

    @classmethod
    def of(cls, layout: ObsLayout, learner_size: int) -> SetLayout:
        """The layout of a learner observation of ``learner_size`` entries: the env
        observation of ``layout`` followed by the ``augment`` tail."""
        flags = tuple(a for f, a, _ in layout.offsets(SLOT) if f.name in FLAG_FIELDS)
        return cls(layout.head_size, layout.slot_size, learner_size - layout.size, flags)

    def slots(self, width: int) -> int | None:
        """The number of slots of a learner observation ``width`` entries wide (None when
        no number of slots gives that width)."""
        rest = width - self.head - self.tail
        return rest // self.slot if rest >= 0 and rest % self.slot == 0 else None

    def split(self, xp: Any, x: Any) -> tuple[Any, Any, Any]:
        """(own (M, head + tail), slots (M, K, slot), valid (M, K) 0/1) of rows x (M, F)."""
        k = self.slots(x.shape[-1])
        if k is None:
            raise ValueError(f"obs: got rows of {x.shape[-1]} entries; allowed: {self.head} "
                             f"head + K x {self.slot} slot + {self.tail} tail entries")
        end = self.head + k * self.slot
        own = xp.concatenate([x[:, :self.head], x[:, end:]], axis=-1)
        slots = xp.reshape(x[:, self.head:end], (x.shape[0], k, self.slot))
        valid = slots[..., self.flags[0]]
        for a in self.flags[1:]:
            valid = xp.maximum(valid, slots[..., a])
        return own, slots, valid


@dataclass(frozen=True)
class SetNet:
    """A deepsets network: its observation layout and sizes (module docstring)."""

    layout: SetLayout
    arch: SetArchSection

    @property
    def pooled_size(self) -> int:
        """Entries of the pool: the slot feature's width (twice that with ``mean_sum``)."""
        return self.arch.phi[-1] * (2 if self.arch.pool == "mean_sum" else 1)

    def sizes(self, net: str, out: int) -> dict[str, tuple[int, ...]]:
        """{``phi_<net>`` / ``rho_<net>``: layer sizes from input to output} of a network
        with ``out`` outputs."""
        lay = self.layout
        return {f"phi_{net}": (lay.slot, *self.arch.phi),
                f"rho_{net}": (lay.head + lay.tail + self.pooled_size, *self.arch.rho, out)}

    def apply(self, xp: Any, params: Mapping[str, Any], net: str, x: Any) -> Any:
        """The outputs (M, out) of network ``net`` on learner observation rows x (M, F),
        any number of slots (module docstring)."""
        own, slots, valid = self.layout.split(xp, x)
        features = xp.tanh(mlp(xp, params, f"phi_{net}", slots))  # (M, K, P)
        weights = valid[..., None]
        total = xp.sum(features * weights, axis=-2)
        mean = total / xp.maximum(xp.sum(weights, axis=-2), 1.0)
        pooled = [mean, total] if self.arch.pool == "mean_sum" else [mean]
        return mlp(xp, params, f"rho_{net}", xp.concatenate([own, *pooled], axis=-1))

    def init(self, keys: Iterator[Any], n_dof: int, critic: bool) -> dict[str, Any]:
        """Orthogonal initial weights (SB3's gains: √2 for every layer but the outputs,
        0.01 for the action mean, 1 for the value) from ``keys``, zero biases: the actor,
        and with ``critic`` the local critic."""
        params: dict[str, Any] = {}
        nets = [("pi", n_dof, 0.01)] + ([("vf", 1, 1.0)] if critic else [])
        for net, out, gain in nets:
            for name, sizes in self.sizes(net, out).items():
                last = gain if name.startswith("rho") else math.sqrt(2.0)
                params.update(dense_layers(keys, name, sizes, last))
        return params

    def meta(self) -> dict[str, Any]:
        """The JSON form of the network (model.json's ``set_arch`` and ``set_layout``)."""
        lay = self.layout
        return {"set_arch": {"phi": list(self.arch.phi), "rho": list(self.arch.rho),
                             "pool": self.arch.pool},
                "set_layout": {"head": lay.head, "slot": lay.slot, "tail": lay.tail,
                               "flags": list(lay.flags)}}
