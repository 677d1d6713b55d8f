"""A trained policy's network as plain arrays: a tanh multilayer perceptron's deterministic action.

Why not the library's own file: Stable-Baselines3's ``.zip`` carries cloudpickled objects (its
schedules, its classes) that run code when loaded, and the project moves no pickle across a file
boundary. The weights are all a finger needs to act, so they go into a ``.npz`` read with
``allow_pickle=False``, and a numpy forward pass (no torch on the finger) gives the same action as
``PPO.predict(observation, deterministic=True)`` (``tests/test_learning.py`` checks it).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fingers_marl.errors import FingersMarlError

#: the file's format tag, stored beside the layers (a file without it is not a policy file)
POLICY_FORMAT = "fingers-marl-mlp-policy-v1"


@dataclass(frozen=True)
class PolicyWeights:
    """Layers ``(weight (out, in), bias (out,))``: tanh after every layer but the last, whose output
    is the action's mean, clipped to [-1, 1] (the action space of the learning form)."""

    layers: tuple[tuple[np.ndarray, np.ndarray], ...]

    def __post_init__(self) -> None:
        if not self.layers:
            raise FingersMarlError("layers=() is not allowed; a policy needs at least one layer")
        for k, (weight, bias) in enumerate(self.layers):
            if weight.ndim != 2 or bias.shape != (weight.shape[0],):
                raise FingersMarlError(f"layer {k} has weight shape {weight.shape} and bias shape "
                                       f"{bias.shape}; the bias must have one value per output row")
            if k and weight.shape[1] != self.layers[k - 1][0].shape[0]:
                raise FingersMarlError(f"layer {k} takes {weight.shape[1]} inputs; layer {k - 1} gives "
                                       f"{self.layers[k - 1][0].shape[0]}")

    @property
    def observation_size(self) -> int:
        return int(self.layers[0][0].shape[1])

    @property
    def action_size(self) -> int:
        return int(self.layers[-1][0].shape[0])

    def act(self, observation: np.ndarray) -> np.ndarray:
        """The deterministic action for one observation (float64)."""
        x = np.asarray(observation, dtype=np.float64)
        if x.shape != (self.observation_size,):
            raise FingersMarlError(f"observation has shape {x.shape}; this policy takes "
                                   f"({self.observation_size},)")
        last = len(self.layers) - 1
        for k, (weight, bias) in enumerate(self.layers):
            x = weight @ x + bias
            if k < last:
                x = np.tanh(x)
        return np.clip(x, -1.0, 1.0)

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        arrays = {"format": np.array(POLICY_FORMAT)}
        for k, (weight, bias) in enumerate(self.layers):
            arrays[f"w{k}"], arrays[f"b{k}"] = weight, bias
        with path.open("wb") as f:
            np.savez(f, **arrays)
        return path


def load_policy(path: str | Path) -> PolicyWeights:
    """Read a file :meth:`PolicyWeights.save` wrote (no pickles: ``allow_pickle=False``)."""
    where = f"policy file {str(path)!r}"
    try:
        with np.load(Path(path), allow_pickle=False) as data:
            arrays = {name: data[name] for name in data.files}
    except (OSError, ValueError) as e:
        raise FingersMarlError(f"{where} cannot be read as a .npz of arrays ({e})") from e
    if "format" not in arrays or str(arrays["format"]) != POLICY_FORMAT:
        raise FingersMarlError(f"{where} is not a {POLICY_FORMAT} file")
    n = sum(name.startswith("w") for name in arrays)
    try:
        layers = tuple((arrays[f"w{k}"].astype(np.float64), arrays[f"b{k}"].astype(np.float64))
                       for k in range(n))
    except KeyError as e:
        raise FingersMarlError(f"{where} is damaged: it lacks {e.args[0]}") from None
    return PolicyWeights(layers)


def policy_from_sb3(model: Any) -> PolicyWeights:
    """The deterministic actor of a Stable-Baselines3 ``MlpPolicy`` with tanh activations (PPO's
    default): its policy network's linear layers, then ``action_net``."""
    import torch

    policy = model.policy
    from stable_baselines3.common.torch_layers import FlattenExtractor

    if policy.activation_fn is not torch.nn.Tanh or not isinstance(policy.pi_features_extractor,
                                                                    FlattenExtractor):
        raise FingersMarlError(f"model's policy ({type(policy).__name__}, {policy.activation_fn.__name__}) "
                               "is not allowed; only an MlpPolicy with tanh activations on flat "
                               "observations can be exported")
    linears = [m for m in policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    linears.append(policy.action_net)
    return PolicyWeights(tuple((m.weight.detach().double().numpy().copy(),
                                m.bias.detach().double().numpy().copy()) for m in linears))
