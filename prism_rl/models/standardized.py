"""The phase-1 encoder as saved and deployed: a :class:`~prism_rl.models.PrismEncoder` behind a fixed
per-feature standardisation (``prism-train-encoder`` trains it, ``StyleEncoder`` runs it)."""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["StandardizedEncoder"]


class StandardizedEncoder(nn.Module):
    """A :class:`~prism_rl.models.PrismEncoder` behind a fixed per-feature standardisation.

    ``forward(history [*, A, T, F], mask [*, A, T]) -> z [*, A, D]`` feeds the inner encoder
    ``(history - mean) / std``: raw local-frame positions span metres while velocities are tenths
    of m/s, and unscaled inputs made the encoder learn stiffness several times slower (measured on
    a 1e4-sample dataset: val stiffness MAE 0.27 vs 0.24 after 5 epochs of Reg only). ``mean`` and
    ``std`` ``[F]`` come from the train split and travel in the ``state_dict``.

    Same call signature and attributes (``out_dim``, ``T``, ``config``) as ``PrismEncoder``, so
    ``StyleEncoder`` takes it as is. :meth:`reconstruct` returns histories in the input units
    (metres, m/s); :meth:`reconstruct_standardized` the standardised ones the loss compares.
    """

    def __init__(self, encoder: nn.Module, mean: torch.Tensor | None = None, std: torch.Tensor | None = None):
        super().__init__()
        f = encoder.config.in_features
        mean = torch.zeros(f) if mean is None else torch.as_tensor(mean, dtype=torch.float32)
        std = torch.ones(f) if std is None else torch.as_tensor(std, dtype=torch.float32)
        if mean.shape != (f,) or std.shape != (f,):
            raise ValueError(f"StandardizedEncoder: mean and std must be [{f}], got {tuple(mean.shape)} and {tuple(std.shape)}")
        if not bool((std > 0).all()):
            raise ValueError(f"StandardizedEncoder: std must be > 0, got {std.tolist()}")
        self.encoder = encoder
        self.register_buffer("mean", mean.clone())
        self.register_buffer("std", std.clone())
        self.out_dim = encoder.out_dim
        self.T = encoder.T
        self.config = encoder.config

    def standardize(self, history: torch.Tensor) -> torch.Tensor:
        """``[..., F]`` input units -> standardised units."""
        return (history - self.mean) / self.std

    def forward(self, history: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return self.encoder(self.standardize(history), mask)

    def reconstruct_standardized(self, z: torch.Tensor) -> torch.Tensor:
        """``z [*, D]`` -> reconstructed history ``[*, T, F]`` in standardised units."""
        return self.encoder.reconstruct(z)

    def reconstruct(self, z: torch.Tensor) -> torch.Tensor:
        """``z [*, D]`` -> reconstructed history ``[*, T, F]`` in input units (metres, m/s)."""
        return self.encoder.reconstruct(z) * self.std + self.mean

    def regress(self, z: torch.Tensor) -> torch.Tensor:
        """``z [*, D]`` -> stiffness ``[*]`` in ``[0, 1]``."""
        return self.encoder.regress(z)
