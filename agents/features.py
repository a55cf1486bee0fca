"""The network a learned coopmcl policy reads its observation with (SB3, PyTorch).

:class:`BeliefExtractor` is a features extractor for the env's ``Dict`` observation: a small
CNN over the belief raster (channels-first uint8, heading channels + map + camera views) and an
MLP over the concatenated vectors (summary, laser, cameras and, for Calibrate, task). Why not
SB3's default ``CombinedExtractor``: its NatureCNN (8×8 stride-4 first layer, 256 features) is
sized for 84×84 Atari frames — on the 64×64 raster its first layer already throws away the
0.4 m structure that tells two symmetric hypotheses apart, and it costs about 4× the
multiply-adds of this one, which matters when PPO trains on two CPU cores.

:class:`BeliefPolicy` is SB3's ``MultiInputPolicy`` (``MultiInputActorCriticPolicy``) with this
extractor as its default, so that a hyper-parameter file names it by its import path
(``policy: agents.features.BeliefPolicy``) in the format rl-zoo3 reads as well — rl-zoo3
evaluates ``policy_kwargs`` in its own namespace, where a custom extractor class is not defined.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import MultiInputActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn


def _conv_out_size(module: nn.Module, shape: tuple[int, ...]) -> int:
    with th.no_grad():
        return int(np.prod(module(th.zeros((1, *shape))).shape[1:]))


class BeliefExtractor(BaseFeaturesExtractor):
    """CNN over the ``raster`` key(s) (3-D uint8 Boxes), MLP over every other (flattened) key.

    Args:
        observation_space: the env's ``Dict`` observation space.
        pool: the raster is first average-pooled by this factor (2: 64×64 → 32×32 cells of 0.8 m
            on the office; a cheap first layer that keeps the mass of every hypothesis).
        cnn_channels: output channels of the three conv layers (3×3 s1, 3×3 s2, 3×3 s2).
        raster_features: width of the linear layer after the CNN.
        vector_features: width of the MLP over the vector keys.

    The raster is divided by 255 here (SB3 does it for image spaces it recognises, and does
    not for this one because its channel count is not 1, 3 or 4).
    """

    def __init__(
        self,
        observation_space: gym.spaces.Dict,
        pool: int = 2,
        cnn_channels: tuple[int, int, int] = (16, 32, 32),
        raster_features: int = 128,
        vector_features: int = 64,
    ) -> None:
        if not isinstance(observation_space, spaces.Dict):
            raise ValueError(f"BeliefExtractor needs a Dict observation space, got {observation_space}")
        image_keys = [k for k, s in observation_space.spaces.items() if len(s.shape) == 3]
        vector_keys = [k for k, s in observation_space.spaces.items() if len(s.shape) != 3]
        if not image_keys:
            raise ValueError(f"BeliefExtractor needs a 3-D raster key; the space has {list(observation_space)}")
        c1, c2, c3 = (int(c) for c in cnn_channels)
        super().__init__(observation_space, features_dim=raster_features * len(image_keys) + vector_features)
        self.image_keys = image_keys
        self.vector_keys = vector_keys
        self.cnns = nn.ModuleDict()
        for key in image_keys:
            shape = observation_space[key].shape
            body = nn.Sequential(
                nn.AvgPool2d(int(pool)) if int(pool) > 1 else nn.Identity(),
                nn.Conv2d(shape[0], c1, kernel_size=3, stride=1, padding=1),
                nn.ReLU(),
                nn.Conv2d(c1, c2, kernel_size=3, stride=2, padding=1),
                nn.ReLU(),
                nn.Conv2d(c2, c3, kernel_size=3, stride=2, padding=1),
                nn.ReLU(),
                nn.Flatten(),
            )
            self.cnns[key] = nn.Sequential(body, nn.Linear(_conv_out_size(body, shape), raster_features), nn.ReLU())
        n_vector = sum(int(np.prod(observation_space[k].shape)) for k in vector_keys)
        self.vector_net = (
            nn.Sequential(nn.Linear(n_vector, vector_features), nn.ReLU()) if n_vector else None
        )
        if self.vector_net is None:
            self._features_dim = raster_features * len(image_keys)

    def forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        parts = [self.cnns[k](observations[k].float() / 255.0) for k in self.image_keys]
        if self.vector_net is not None:
            vectors = th.cat([observations[k].flatten(start_dim=1).float() for k in self.vector_keys], dim=1)
            parts.append(self.vector_net(vectors))
        return th.cat(parts, dim=1)


class BeliefPolicy(MultiInputActorCriticPolicy):
    """``MultiInputPolicy`` with :class:`BeliefExtractor` as its default features extractor."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("features_extractor_class", BeliefExtractor)
        # Images here are not normalised by SB3 (see BeliefExtractor); say so explicitly.
        kwargs.setdefault("normalize_images", False)
        super().__init__(*args, **kwargs)
