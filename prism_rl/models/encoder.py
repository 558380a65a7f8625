"""The PRISM encoder: agents' trajectory histories in, one Interaction Style Vector per agent out.

Shapes: ``*`` is any batch shape (e.g. ``[N]`` envs), ``A`` agent slots (robot included), ``T``
history frames, ``F = 4`` features ``[px, py, vx, vy]`` in the local frame, ``D`` the style size.

Architecture (paper, section 3.1), per env:

1. every frame of every agent is embedded once (``Linear(F, d_model)`` plus a sinusoidal positional
   encoding over the ``T`` frames); these frame tokens are the *context* of every target of that env;
2. ``layers`` dual-stage blocks update each target's own token stream:
   temporal self-attention over the target's valid frames, then cross-attention from the target's
   frames to the context tokens of all *other* agents (robot included) with invalid frames, padded
   slots and the target's own frames masked out, then a feed-forward layer; every sub-layer has a
   residual connection and a LayerNorm;
3. the target's stream is mean-pooled over its valid frames and projected by a two-layer MLP with
   GELU to ``z`` ``[*, A, D]``.

The context keys/values are projected once per env and shared by all ``A`` targets through one
masked attention call (``[A*T queries] x [A*T keys]`` per env), so nothing is re-embedded per
target. A target with no valid context token (it is alone) gets a zero cross-attention update, and
a slot with no valid frame at all (padding) gets ``z = 0``; neither produces NaN. Empty slots are
dropped before the attention (attention is permutation-equivariant over slots), so padding costs
nothing.

Phase 1 heads: :meth:`PrismEncoder.reconstruct` (``z -> [*, A, T, F]``, the target's own history)
and :meth:`PrismEncoder.regress` (``z -> mu`` in ``[0, 1]``, ``[*, A]``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn

from prism_rl.validation import Checker

__all__ = ["PrismEncoder", "PrismEncoderConfig"]


@dataclass
class PrismEncoderConfig:
    """Sizes of :class:`PrismEncoder`.

    Attributes:
        d_model: width of the frame tokens and of every attention / feed-forward layer.
        heads: attention heads per attention layer; must divide ``d_model``. (On CPU the fused
            attention kernel is markedly slower with small head sizes: at ``d_model = 64``, 4 heads
            ran about 1.3-2x slower than 2 on the 2-core development machine.)
        layers: number of dual-stage blocks (self-attention, cross-attention, feed-forward).
        D: size of the Interaction Style Vector ``z`` (the encoder's ``out_dim``).
        dropout: dropout probability in attention and feed-forward layers (training only), in
            ``[0, 1)``. Attention dropout makes CPU training much slower (no fused kernel).
        T: history frames; the encoder accepts exactly ``T`` frames (the reconstruction decoder
            outputs ``T`` frames).
        in_features: features per frame (``[px, py, vx, vy]``: 4).
        ffn_dim: hidden width of each block's feed-forward layer.
        head_hidden: hidden width of the two-layer output MLP (pooled feature -> ``z``).
        decoder_hidden: hidden width of the reconstruction decoder (``z -> [T, in_features]``).
        regressor_hidden: hidden width of the stiffness regression head (``z -> mu``).
        pe_base: base of the sinusoidal positional encoding.
        norm_first: LayerNorm before each sub-layer (pre-norm) instead of after (post-norm, as in
            the original Transformer).

    Examples:
        >>> cfg = PrismEncoderConfig(d_model=32, heads=4, layers=1)
        >>> cfg.D
        128
    """

    d_model: int = 64
    heads: int = 2
    layers: int = 1
    D: int = 128
    dropout: float = 0.1
    T: int = 30
    in_features: int = 4
    ffn_dim: int = 128
    head_hidden: int = 128
    decoder_hidden: int = 128
    regressor_hidden: int = 64
    pe_base: float = 10000.0
    norm_first: bool = False

    def __post_init__(self) -> None:
        Checker(self, "PrismEncoderConfig.").types()  # integers, finite numbers, booleans
        for name in ("d_model", "heads", "layers", "D", "T", "in_features", "ffn_dim",
                     "head_hidden", "decoder_hidden", "regressor_hidden"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"PrismEncoderConfig.{name} must be an int >= 1, got {value!r}")
        if self.d_model % self.heads != 0:
            raise ValueError(
                f"PrismEncoderConfig.heads ({self.heads}) must divide d_model ({self.d_model})"
            )
        if not 0.0 <= float(self.dropout) < 1.0:
            raise ValueError(f"PrismEncoderConfig.dropout must be in [0, 1), got {self.dropout!r}")
        if not float(self.pe_base) > 1.0:
            raise ValueError(f"PrismEncoderConfig.pe_base must be > 1, got {self.pe_base!r}")


def sinusoidal_encoding(length: int, dim: int, base: float) -> torch.Tensor:
    """The Transformer's fixed positional encoding, ``[length, dim]``.

    Examples:
        >>> sinusoidal_encoding(30, 8, 10000.0).shape
        torch.Size([30, 8])
    """
    position = torch.arange(length, dtype=torch.float32)[:, None]
    freq = torch.exp(torch.arange(0, dim, 2, dtype=torch.float32) * (-math.log(base) / dim))
    pe = torch.zeros(length, dim)
    pe[:, 0::2] = torch.sin(position * freq)
    pe[:, 1::2] = torch.cos(position * freq[: dim // 2])
    return pe


class _MaskedAttention(nn.Module):
    """Multi-head attention with an additive bias; a query with no allowed key outputs 0.

    ``query`` ``[B, L, d]``, ``context`` ``[B, S, d]``, ``bias`` broadcastable to ``[B, 1, L, S]``
    (0 where the query may attend to the key, -inf elsewhere; finite for every row) and
    ``has_key`` ``[B, L, 1]`` (False for rows with no allowed key: their output is zeroed) ->
    ``[B, L, d]``.
    """

    def __init__(self, d_model: int, heads: int, dropout: float):
        super().__init__()
        self.heads = heads
        self.dropout = dropout
        self.q_proj = nn.Linear(d_model, d_model)
        self.kv_proj = nn.Linear(d_model, 2 * d_model)
        self.out_proj = nn.Linear(d_model, d_model)

    def forward(
        self, query: torch.Tensor, context: torch.Tensor, bias: torch.Tensor, has_key: torch.Tensor
    ) -> torch.Tensor:
        b, length, d = query.shape
        s = context.shape[1]
        h = self.heads
        q = self.q_proj(query).view(b, length, h, d // h).transpose(1, 2)
        k, v = self.kv_proj(context).view(b, s, 2, h, d // h).permute(2, 0, 3, 1, 4).unbind(0)
        out = F.scaled_dot_product_attention(
            q, k, v, attn_mask=bias, dropout_p=self.dropout if self.training else 0.0
        )
        out = self.out_proj(out.transpose(1, 2).reshape(b, length, d))
        return out * has_key.to(out.dtype)


class _DualStageBlock(nn.Module):
    """Temporal self-attention -> cross-attention to the shared context -> feed-forward."""

    def __init__(self, cfg: PrismEncoderConfig):
        super().__init__()
        d = cfg.d_model
        self.norm_first = cfg.norm_first
        self.self_attn = _MaskedAttention(d, cfg.heads, cfg.dropout)
        self.cross_attn = _MaskedAttention(d, cfg.heads, cfg.dropout)
        self.ffn = nn.Sequential(
            nn.Linear(d, cfg.ffn_dim), nn.GELU(), nn.Dropout(cfg.dropout), nn.Linear(cfg.ffn_dim, d)
        )
        self.norms = nn.ModuleList(nn.LayerNorm(d) for _ in range(3))
        self.drop = nn.Dropout(cfg.dropout)

    def _sublayer(self, x: torch.Tensor, i: int, fn) -> torch.Tensor:
        if self.norm_first:
            return x + self.drop(fn(self.norms[i](x)))
        return self.norms[i](x + self.drop(fn(x)))

    def forward(
        self,
        stream: torch.Tensor,
        context: torch.Tensor,
        self_mask: tuple[torch.Tensor, torch.Tensor],
        cross_mask: tuple[torch.Tensor, torch.Tensor],
    ) -> torch.Tensor:
        """``stream`` ``[M, Q, T, d]`` (the targets), ``context`` ``[M, A*T, d]`` (every agent);
        ``self_mask`` and ``cross_mask`` are ``(bias, has_key)`` pairs for the ``[M*Q, T, T]``
        self-attention and the ``[M, Q*T, A*T]`` cross-attention -> ``[M, Q, T, d]``."""
        m, a, t, d = stream.shape
        x = stream.reshape(m * a, t, d)
        x = self._sublayer(x, 0, lambda y: self.self_attn(y, y, *self_mask))
        x = x.reshape(m, a * t, d)
        x = self._sublayer(x, 1, lambda y: self.cross_attn(y, context, *cross_mask))
        x = self._sublayer(x, 2, self.ffn)
        return x.reshape(m, a, t, d)


class PrismEncoder(nn.Module):
    """Dual-stage Transformer: ``forward(history, mask) -> z``.

    Args:
        config: a :class:`PrismEncoderConfig` (default sizes when omitted).
        **overrides: fields of :class:`PrismEncoderConfig` to override (``PrismEncoder(D=64)``).

    Shapes:
        ``history`` ``[*, A, T, F]`` (F = ``in_features`` = 4: ``[px, py, vx, vy]`` in the local
        frame), ``mask`` ``[*, A, T]`` bool (True: the frame is valid) -> ``z`` ``[*, A, D]``.
        Target ``i``'s context is every valid frame of every other slot of the same env.

    Attributes:
        out_dim: ``D``, the size of ``z``.
        config: the config it was built from.

    Examples:
        >>> import torch
        >>> enc = PrismEncoder(d_model=32, heads=4, layers=1, D=16, T=5).eval()
        >>> history = torch.randn(3, 6, 5, 4)            # 3 envs, 6 agents, 5 frames
        >>> mask = torch.ones(3, 6, 5, dtype=torch.bool)
        >>> z = enc(history, mask)
        >>> z.shape, enc.out_dim
        (torch.Size([3, 6, 16]), 16)
        >>> enc.reconstruct(z).shape, enc.regress(z).shape
        (torch.Size([3, 6, 5, 4]), torch.Size([3, 6]))
    """

    def __init__(self, config: PrismEncoderConfig | None = None, **overrides):
        super().__init__()
        if config is None:
            config = PrismEncoderConfig(**overrides)
        elif overrides:
            config = PrismEncoderConfig(**{**asdict(config), **overrides})
        self.config = config
        self.out_dim = config.D
        self.T = config.T
        d = config.d_model
        self.embed = nn.Linear(config.in_features, d)
        self.register_buffer(
            "positional_encoding", sinusoidal_encoding(config.T, d, config.pe_base), persistent=False
        )
        self.embed_drop = nn.Dropout(config.dropout)
        self.blocks = nn.ModuleList(_DualStageBlock(config) for _ in range(config.layers))
        self.head = nn.Sequential(
            nn.Linear(d, config.head_hidden), nn.GELU(), nn.Linear(config.head_hidden, config.D)
        )
        self.decoder = nn.Sequential(
            nn.Linear(config.D, config.decoder_hidden),
            nn.GELU(),
            nn.Linear(config.decoder_hidden, config.T * config.in_features),
        )
        self.regressor = nn.Sequential(
            nn.Linear(config.D, config.regressor_hidden),
            nn.GELU(),
            nn.Linear(config.regressor_hidden, 1),
        )
        self._not_self_cache: dict[tuple, torch.Tensor] = {}

    def _check_inputs(self, history: torch.Tensor, mask: torch.Tensor) -> None:
        cfg = self.config
        if history.ndim < 3 or history.shape[-1] != cfg.in_features or history.shape[-2] != cfg.T:
            raise ValueError(
                f"PrismEncoder: history must have shape [*, A, T={cfg.T}, {cfg.in_features}], "
                f"got {list(history.shape)}"
            )
        if mask.shape != history.shape[:-1]:
            raise ValueError(
                f"PrismEncoder: mask must have shape {list(history.shape[:-1])} "
                f"(history's [*, A, T]), got {list(mask.shape)}"
            )

    def _not_self_bias(self, q: int, a: int, t: int, device, dtype) -> torch.Tensor:
        """``[q*T, a*T]``: 0 where the query frame (agent ``< q``) and the key frame (agent ``< a``)
        belong to different agents, -inf where they belong to the same one."""
        key = (q, a, t, device, dtype)
        cached = self._not_self_cache.get(key)
        if cached is None:
            query_agent = torch.arange(q, device=device).repeat_interleave(t)
            key_agent = torch.arange(a, device=device).repeat_interleave(t)
            cached = torch.zeros(q * t, a * t, device=device, dtype=dtype)
            cached.masked_fill_(query_agent[:, None] == key_agent[None, :], float("-inf"))
            self._not_self_cache[key] = cached
        return cached

    def forward(
        self, history: torch.Tensor, mask: torch.Tensor, targets: torch.Tensor | None = None
    ) -> torch.Tensor:
        """``history`` ``[*, A, T, F]``, ``mask`` ``[*, A, T]`` -> ``z`` ``[*, A, D]``.

        ``targets`` ``[*, A]`` bool (optional): compute ``z`` only for these slots (every present
        agent still serves as context); the other slots get ``z = 0``. A slot without any valid
        frame always gets ``z = 0``. Only the targets' own streams are computed, so passing the
        targets that need an estimate saves their share of the work.
        """
        self._check_inputs(history, mask)
        batch = history.shape[:-3]
        a, t, f = history.shape[-3:]
        x = history.reshape(-1, a, t, f)
        valid = mask.reshape(-1, a, t).to(torch.bool)
        present = valid.any(-1)  # [M, A]
        if targets is None:
            wanted = present
        else:
            if targets.shape != history.shape[:-2]:
                raise ValueError(
                    f"PrismEncoder: targets must have shape {list(history.shape[:-2])} "
                    f"(history's [*, A]), got {list(targets.shape)}"
                )
            wanted = targets.reshape(-1, a).to(torch.bool) & present
        z = x.new_zeros(x.shape[0], a, self.out_dim, dtype=self.embed.weight.dtype)
        n_query = int(wanted.sum(-1).max()) if wanted.numel() else 0
        if n_query == 0:
            return z.reshape(*batch, a, self.out_dim)
        n_context = int(present.sum(-1).max())
        if n_context < a or n_query < n_context:
            # Attention is permutation-equivariant over slots: order each env's slots as
            # targets, other present agents, empty slots; keep the columns the fullest env needs.
            rank = (~wanted).to(torch.int8) + (~present).to(torch.int8)
            order = torch.argsort(rank, dim=-1, stable=True)[:, :n_context]
            x = x.gather(1, order[:, :, None, None].expand(-1, -1, t, f))
            valid = valid.gather(1, order[:, :, None].expand(-1, -1, t))
            keep = wanted.gather(1, order[:, :n_query])
            z_query = self._encode(x, valid, n_query) * keep[..., None].to(z.dtype)
            z.scatter_(1, order[:, :n_query, None].expand(-1, -1, self.out_dim), z_query)
        else:
            z = self._encode(x, valid, n_query) * wanted[..., None].to(z.dtype)
        return z.reshape(*batch, a, self.out_dim)

    def _masks(self, valid: torch.Tensor, n_query: int, dtype: torch.dtype):
        """Attention biases from the frame validity ``[M, A, T]`` (queries: the first
        ``n_query`` agents).

        Self-attention (``[M*Q, 1, 1, T]``): a frame may attend to the valid frames of its own
        agent. Cross-attention (``[M, 1, Q*T, A*T]``): a frame of target ``q`` may attend to the
        valid frames of every agent ``b != q``. Rows with no allowed key get a finite bias and
        ``has_key = False``.
        """
        m, a, t = valid.shape
        q = n_query
        neg_inf = torch.tensor(float("-inf"), dtype=dtype, device=valid.device)
        zero = torch.zeros((), dtype=dtype, device=valid.device)
        counts = valid.sum(-1)  # [M, A]
        own = counts[:, :q] > 0
        key_bias = torch.where(valid[:, :q] | ~own[..., None], zero, neg_inf)  # [M, Q, T]
        self_mask = (key_bias.reshape(m * q, 1, 1, t), own.reshape(m * q, 1, 1).expand(m * q, t, 1))
        others = (counts.sum(-1, keepdim=True) - counts[:, :q]) > 0  # [M, Q]: another valid frame
        cross_bias = self._not_self_bias(q, a, t, valid.device, dtype) + torch.where(
            valid, zero, neg_inf
        ).reshape(m, 1, a * t)
        has_key = others[..., None].expand(m, q, t).reshape(m, q * t, 1)
        if not bool(others.all()):
            cross_bias = cross_bias.masked_fill(~has_key, 0.0)
        return self_mask, (cross_bias.unsqueeze(1), has_key)

    def _encode(self, x: torch.Tensor, valid: torch.Tensor, n_query: int) -> torch.Tensor:
        """``x`` ``[M, A, T, F]``, ``valid`` ``[M, A, T]`` -> ``z`` ``[M, Q, D]`` of the first
        ``Q = n_query`` agents (every agent is context)."""
        m, a, t, _ = x.shape
        x = x.to(self.embed.weight.dtype) * valid.unsqueeze(-1).to(self.embed.weight.dtype)
        tokens = self.embed_drop(self.embed(x) + self.positional_encoding)  # [M, A, T, d]
        context = tokens.reshape(m, a * t, -1)  # embedded once, shared by every target of the env
        self_mask, cross_mask = self._masks(valid, n_query, tokens.dtype)
        stream = tokens[:, :n_query]
        for block in self.blocks:
            stream = block(stream, context, self_mask, cross_mask)
        weights = valid[:, :n_query].to(stream.dtype).unsqueeze(-1)
        pooled = (stream * weights).sum(-2) / weights.sum(-2).clamp_min(1.0)
        return self.head(pooled)

    def reconstruct(self, z: torch.Tensor) -> torch.Tensor:
        """Reconstruction decoder: ``z`` ``[*, D]`` -> the target's own history ``[*, T, F]``."""
        return self.decoder(z).unflatten(-1, (self.config.T, self.config.in_features))

    def regress(self, z: torch.Tensor) -> torch.Tensor:
        """Stiffness regression head: ``z`` ``[*, D]`` -> ``mu`` ``[*]`` in ``[0, 1]`` (sigmoid)."""
        return torch.sigmoid(self.regressor(z)).squeeze(-1)
