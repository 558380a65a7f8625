"""PRISM's phase-1 objective (paper eq. 2-4): ``1.0 * Recon + 1.0 * RnC + 0.1 * Reg``.

- Recon: mean squared error of the reconstructed history ``X_hat`` ``[B, T, F]`` against the target's
  own history ``X`` (mean over valid frames and features).
- RnC: :func:`~prism_rl.objectives.rnc.rnc_loss` on the Interaction Style Vectors ``z`` ``[B, D]``.
- Reg: mean squared error of the regression head's ``mu_hat`` ``[B]`` against ``mu``.

Every term can be switched off and weighted (:class:`PrismLossConfig`); the seven rows of the paper's
Table 1 are the seven non-empty subsets of the three terms.

Probe heads. A row without Recon (or Reg) still has to report a reconstruction ADE (or a stiffness
MAE). With ``probe_disabled_heads=True`` the head of a disabled term is still fitted, on
*stop-gradient* ``z``: it learns to read what ``z`` already holds but never shapes ``z``. Call
:meth:`PrismLoss.head_input` to get each head's input (``z``, ``z.detach()`` or ``None``); its loss is
added to ``total`` (so the head trains) but not to ``objective`` (the number to select checkpoints
by, comparable across runs of one row).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from prism_rl.objectives.rnc import rnc_loss
from prism_rl.validation import Checker

__all__ = ["PrismLossConfig", "PrismLoss", "TERMS"]

#: Names of the three terms, in the paper's order.
TERMS = ("recon", "rnc", "reg")


@dataclass
class PrismLossConfig:
    """Weights and switches of the PRISM objective (defaults: the paper's full model).

    Attributes:
        use_recon: include the reconstruction MSE in the objective.
        use_rnc: include Rank-N-Contrast.
        use_reg: include the stiffness-regression MSE.
        recon_weight: lambda_Recon (paper 1.0; ``conf/train_encoder.yaml`` uses 5.0 for every Table 1
            row, on this MSE in metres and m/s: the paper does not state its Recon's scale, see docs/table1).
        rnc_weight: lambda_RnC (paper 1.0).
        reg_weight: lambda_Reg (paper 0.1).
        temperature: RnC temperature tau (paper 2.0).
        probe_disabled_heads: fit the heads of disabled terms on stop-gradient ``z`` (see module doc).
        probe_weight: weight of a probe head's loss in ``total`` (it never reaches the encoder).
    """

    use_recon: bool = True
    use_rnc: bool = True
    use_reg: bool = True
    recon_weight: float = 1.0
    rnc_weight: float = 1.0
    reg_weight: float = 0.1
    temperature: float = 2.0
    probe_disabled_heads: bool = True
    probe_weight: float = 1.0

    def __post_init__(self) -> None:
        Checker(self, "PrismLossConfig.").types()  # booleans, finite numbers
        if not (self.use_recon or self.use_rnc or self.use_reg):
            raise ValueError(
                "PrismLossConfig: at least one of use_recon, use_rnc, use_reg must be True"
            )
        for name in ("recon_weight", "rnc_weight", "reg_weight", "probe_weight"):
            value = getattr(self, name)
            if not float(value) >= 0.0:
                raise ValueError(f"PrismLossConfig.{name} must be >= 0, got {value}")
        if not float(self.temperature) > 0.0:
            raise ValueError(f"PrismLossConfig.temperature must be > 0, got {self.temperature}")

    def enabled(self, term: str) -> bool:
        """Whether ``term`` (one of :data:`TERMS`) is part of the objective."""
        if term not in TERMS:
            raise KeyError(f"unknown PRISM loss term {term!r}; valid terms: {', '.join(TERMS)}")
        return bool(getattr(self, f"use_{term}"))

    def weight(self, term: str) -> float:
        """lambda of ``term`` (one of :data:`TERMS`)."""
        self.enabled(term)  # validates the name
        return float(getattr(self, f"{term}_weight"))


def masked_mse(pred: torch.Tensor, target: torch.Tensor, frame_mask: torch.Tensor | None) -> torch.Tensor:
    """Mean squared error of ``pred`` vs ``target`` ``[B, T, F]`` over the frames where ``frame_mask``
    ``[B, T]`` is True (all frames when None)."""
    if pred.shape != target.shape:
        raise ValueError(
            f"reconstruction shape {tuple(pred.shape)} does not match target shape {tuple(target.shape)}"
        )
    sq = (pred - target).pow(2)
    if frame_mask is None:
        return sq.mean()
    if frame_mask.shape != pred.shape[:-1]:
        raise ValueError(
            f"frame_mask shape {tuple(frame_mask.shape)} must be the target's leading shape "
            f"{tuple(pred.shape[:-1])}"
        )
    weight = frame_mask.to(sq.dtype).unsqueeze(-1)
    count = weight.sum() * sq.shape[-1]
    return (sq * weight).sum() / count.clamp_min(1.0)


class PrismLoss(nn.Module):
    """``total = sum of enabled lambda_t * L_t (+ probe terms)``; see the module docstring.

    Args:
        config: :class:`PrismLossConfig`.

    ``forward(z, mu, target=None, recon=None, mu_hat=None, frame_mask=None) -> (total, terms)``:

    - ``z`` ``[B, D]`` style vectors, ``mu`` ``[B]`` ground-truth stiffness;
    - ``target`` ``[B, T, F]`` the target's own history and ``recon`` ``[B, T, F]`` its reconstruction
      (needed when Recon is enabled; optional probe otherwise);
    - ``mu_hat`` ``[B]`` the regression head's output (needed when Reg is enabled; optional probe);
    - ``frame_mask`` ``[B, T]`` bool: frames counted by Recon (all when None).

    Returns ``total`` (scalar to backpropagate) and ``terms``: a dict of 0-dim tensors with the
    *unweighted* value of every computed term (``"recon"``, ``"rnc"``, ``"reg"``), ``"objective"``
    (weighted sum of the enabled terms) and ``"total"``.

    Examples:
        >>> import torch
        >>> loss = PrismLoss(PrismLossConfig(use_recon=False))
        >>> z, mu = torch.randn(8, 16), torch.rand(8)
        >>> total, terms = loss(z, mu, mu_hat=torch.full((8,), 0.5))
        >>> sorted(terms)
        ['objective', 'reg', 'rnc', 'total']
    """

    def __init__(self, config: PrismLossConfig | None = None) -> None:
        super().__init__()
        self.config = config if config is not None else PrismLossConfig()

    def head_input(self, z: torch.Tensor, term: str) -> torch.Tensor | None:
        """Input of the head of ``term`` (``"recon"`` or ``"reg"``): ``z`` when the term is enabled,
        ``z.detach()`` when it is disabled and probed, ``None`` when the head is not trained at all."""
        if term not in ("recon", "reg"):
            raise KeyError(f"head_input: term must be 'recon' or 'reg', got {term!r}")
        if self.config.enabled(term):
            return z
        return z.detach() if self.config.probe_disabled_heads else None

    def forward(
        self,
        z: torch.Tensor,
        mu: torch.Tensor,
        target: torch.Tensor | None = None,
        recon: torch.Tensor | None = None,
        mu_hat: torch.Tensor | None = None,
        frame_mask: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        cfg = self.config
        if z.dim() != 2 or mu.shape != z.shape[:1]:
            raise ValueError(
                f"PrismLoss: z must be [B, D] and mu [B]; got z {tuple(z.shape)}, mu {tuple(mu.shape)}"
            )
        terms: dict[str, torch.Tensor] = {}
        objective = z.new_zeros(())
        probes = z.new_zeros(())

        if recon is not None or cfg.use_recon:
            if recon is None or target is None:
                raise ValueError("PrismLoss: use_recon=True needs both target and recon [B, T, F]")
            terms["recon"] = masked_mse(recon, target, frame_mask)
        if cfg.use_rnc:
            terms["rnc"] = rnc_loss(z, mu, temperature=cfg.temperature)
        if mu_hat is not None or cfg.use_reg:
            if mu_hat is None:
                raise ValueError("PrismLoss: use_reg=True needs mu_hat [B]")
            if mu_hat.shape != mu.shape:
                raise ValueError(
                    f"PrismLoss: mu_hat shape {tuple(mu_hat.shape)} must equal mu shape {tuple(mu.shape)}"
                )
            terms["reg"] = (mu_hat - mu.to(mu_hat.dtype)).pow(2).mean()

        for term, value in terms.items():
            if cfg.enabled(term):
                objective = objective + cfg.weight(term) * value
            else:
                probes = probes + cfg.probe_weight * value
        terms["objective"] = objective
        total = objective + probes
        terms["total"] = total
        return total, terms
