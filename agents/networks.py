"""The dense layers both of the JAX trainer's networks are made of: the MLP
(:mod:`uuv_marl.agents.jax_ppo`) and the DeepSets network (:mod:`uuv_marl.agents.set_policy`),
in one module that neither imports back."""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from typing import Any


def dense_layers(keys: Iterator[Any], net: str, sizes: Sequence[int], out_gain: float
                 ) -> dict[str, Any]:
    """``{net0_w, net0_b, ...}`` float32 of the layers through ``sizes`` (input, hidden...,
    output): weights (in, out) orthogonal with gain √2, ``out_gain`` for the last layer,
    one key of ``keys`` each in order; biases zero."""
    import jax
    import jax.numpy as jnp

    params: dict[str, Any] = {}
    for i in range(len(sizes) - 1):
        gain = math.sqrt(2.0) if i < len(sizes) - 2 else out_gain
        init = jax.nn.initializers.orthogonal(gain)
        params[f"{net}{i}_w"] = init(next(keys), (sizes[i], sizes[i + 1]), jnp.float32)
        params[f"{net}{i}_b"] = jnp.zeros((sizes[i + 1],), jnp.float32)
    return params


def mlp(xp: Any, params: Mapping[str, Any], net: str, x: Any) -> Any:
    """The tanh MLP ``net`` ("pi" or "vf"; a deepsets network's ``phi_pi``, ...) on rows x
    (M, F) (or (..., F): the layers act on the last axis), any namespace (numpy for the
    saved policy, jax.numpy in training)."""
    depth = sum(1 for k in params if k.startswith(net) and k.endswith("_w"))
    for i in range(depth):
        x = x @ params[f"{net}{i}_w"] + params[f"{net}{i}_b"]
        if i < depth - 1:
            x = xp.tanh(x)
    return x


__all__ = ["dense_layers", "mlp"]
