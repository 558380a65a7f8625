"""PRISM phase-1 objectives: Rank-N-Contrast and the weighted total loss (paper eq. 1-4)."""

from prism_rl.objectives.prism import TERMS, PrismLoss, PrismLossConfig, masked_mse
from prism_rl.objectives.rnc import pairwise_distance, rnc_loss

__all__ = ["rnc_loss", "pairwise_distance", "PrismLoss", "PrismLossConfig", "TERMS", "masked_mse"]
