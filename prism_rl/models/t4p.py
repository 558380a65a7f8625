"""A T4P-style scene encoder: the baseline representation of the paper's Fig. 3 (a) and Table 1.

T4P (Park et al., CVPR 2024, "Test-Time Training of Trajectory Prediction via Masked Autoencoder
and Actor-specific Token Memory"; public code: github.com/daeheepark/T4P) is a trajectory
predictor built on Forecast-MAE: every actor of a scene becomes one *history token* and one
*future token*, a transformer runs over the tokens of the scene, and it is pre-trained as a
masked autoencoder that hides whole actors' histories or futures and reconstructs them. At test
time each actor gets its own learnable *actor token* (the actor-specific token memory), started
from its type's token and adapted by gradient steps on the frames observed so far.

This module is that model for this project's data, one scene = one frame of the interaction
dataset (``[A, T, 4]`` local-frame ``[px, py, vx, vy]`` windows of every agent slot, robot
included, ``T = 30``). A window is split into an observed *history* (its first
``T_h = T - future_frames`` frames) and a *future* (its last ``future_frames``), as T4P splits a
track at the present.

Per actor ``i`` (shapes for ``M`` scenes, ``A`` slots, ``d = d_model``):

- *anchor* ``c_i`` ``[M, A, 4]``: position and velocity at the last valid history frame (T4P:
  position and heading at the present). It feeds the positional embedding of both tokens and of
  the decoder's query, so it stays visible when a token is hidden (as in T4P);
- *history token*: ``MLP([p_t - c_i, v_t, valid_t]_{t < T_h})`` + ``pos_embed(c_i)`` + actor token;
- *future token*: ``MLP([p_t - c_i, valid_t]_{t >= T_h})`` + ``pos_embed(c_i)`` + actor token;
- the scene transformer (``layers`` pre-norm blocks, attention over the visible tokens only);
- the MAE decoder (``decoder_layers`` blocks): visible tokens re-embedded, hidden ones replaced
  by a learned mask token (one for histories, one for futures), plus ``decoder_pos_embed(c_i)``;
  linear heads give the history ``[T_h, 2]`` and the future ``[T_f, 2]`` relative to the anchor;
- a forecasting head on the history-only encoding: ``MLP(token) -> [T_f, 2]``.

Pre-training (:meth:`T4PEncoder.pretext_loss`, no stiffness labels): the forecasting loss of
the history-only pass (T4P's ``others_reg_loss``) plus the MAE losses of a
random masking that, as T4P's ``agent_random_masking``, keeps the future of a random
``floor((1 - mask_ratio) n)`` of the ``n`` actors that have both parts and hides their history,
and hides the future of every other actor: each actor shows exactly one of its two parts.

**The representation handed downstream** (:meth:`T4PEncoder.forward`, what ``StyleEncoder``
gets): actor ``i``'s token at the output of the scene transformer, run on the history tokens of
the latest ``T_h`` frames of the window (the present is the window's last frame) with the
actor tokens adapted at test time. This is what T4P hands on for an actor: in its
``forward_forecast`` the scene encoder's output token of the focal actor goes to the multimodal
decoder and those of the other actors to the dense predictor. It is the only per-actor summary
T4P forms (everything it predicts about the actor is read from it), so it is the natural
counterpart of PRISM's ``z``. ``out_dim = d_model``.

**Test-time training** (:meth:`T4PEncoder.adapt`): the actor tokens ``[M, A, d]`` (started from
the type token, or from tokens a caller kept from earlier calls) take ``ttt_steps`` Adam steps
(``ttt_lr``) on the deterministic pretext loss of the window, :meth:`window_loss`: the window's
first ``T_h`` frames are the history, its last ``T_f`` the now observed future; the loss is the
forecast of that future plus the MAE reconstruction with every future hidden and with every
history hidden. Gradients go to the tokens only; the network's weights never change. The loss
is the sum over scenes of each scene's mean, so an actor's adapted token does not depend on
which other scenes share the batch.

Kept from T4P: one token per actor part (history / future) and a transformer over the actors of
the scene; the complementary actor-level masking with ratio 0.5; mask tokens and a positional
embedding of the anchor in the decoder; L1 reconstruction of hidden histories and futures; a
forecasting loss trained jointly; per-actor tokens initialised from the type token and adapted by
Adam at test time from observed frames only.

Simplified, and why:

- no lanes and no lane masking: the arena has no lane graph (furniture is not in the data);
- one actor type (T4P: vehicle, pedestrian, ...): the encoder contract ``forward(history,
  mask)`` carries no types, and PRISM's encoder does not tell the robot apart either;
- a two-layer MLP over an actor's flattened frames replaces Forecast-MAE's neighbourhood-attention
  temporal encoder: 20 frames at 10 Hz, and a CPU budget;
- one deterministic forecast instead of T4P's six-mode decoder with a mode classifier: Table 1
  needs a representation, not multimodal predictions; the forecast is the unimodal
  ``dense_predictor`` T4P applies to its non-focal actors;
- the test-time loop adapts only the actor tokens; T4P also fine-tunes the whole network at a
  smaller learning rate. A frozen network keeps the representation comparable across calls and
  is what ``StyleEncoder``'s contract (a frozen encoder) allows;
- token memory spans one call: ``forward`` has no actor identities, so each call starts from the
  type token and adapts on the 3 s window. Callers with ids can carry tokens across calls
  (``adapt(..., tokens=...)`` / ``encode(..., tokens=...)``), as T4P's memory does across a scene;
- pedestrians have no heading: the anchor is position and velocity instead of position and yaw;
- the representation reads the latest 2 s (``T_h`` frames) of the 3 s window PRISM reads: the
  history length the network is pre-trained on;
- no dropout / drop-path (CPU speed; the data is plentiful), smaller sizes (``conf/model/t4p.yaml``).

Inputs are scaled by two buffers (``feature_scale``: a position scale in m and a velocity scale
in m/s, set from the train split by the trainer; relative geometry is kept), outputs are in
metres.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import NamedTuple

import torch
from torch import nn

from prism_rl.models.encoder import _MaskedAttention
from prism_rl.validation import Checker

__all__ = ["T4PConfig", "T4PEncoder", "random_visibility"]


@dataclass
class T4PConfig:
    """Sizes and pretext settings of :class:`T4PEncoder` (mirrors ``conf/model/t4p.yaml``).

    Attributes:
        d_model: token width; also ``out_dim``, the size of the representation.
        heads: attention heads (must divide ``d_model``).
        layers: scene-transformer blocks (T4P: 4).
        decoder_layers: MAE decoder blocks (T4P: 4).
        ffn_dim: hidden width of every block's feed-forward layer.
        embed_hidden: hidden width of the per-actor history / future embedding MLPs.
        forecast_hidden: hidden width of the forecasting head (T4P's ``dense_predictor``: 256).
        T: frames of a window (``data.history``).
        future_frames: ``T_f``, the last frames of a window that are its future; the first
            ``T_h = T - T_f`` are the history, and the representation reads the latest ``T_h``.
        in_features: features per frame; must be 4 (``[px, py, vx, vy]``).
        mask_ratio: fraction of the actors with both parts whose *history* is hidden (their future
            is shown); the others show their history and hide their future. In ``(0, 1)``; T4P: 0.5.
        ttt_steps: test-time Adam steps on the actor tokens in :meth:`T4PEncoder.forward` (0: none).
        ttt_lr: their learning rate (T4P's ``lr2``: 0.01).
        forecast_weight, history_weight, future_weight: weights of the forecasting loss and of
            the hidden-history / hidden-future reconstruction losses (T4P: 1, 1, 1).
    """

    d_model: int = 64
    heads: int = 2
    layers: int = 2
    decoder_layers: int = 1
    ffn_dim: int = 128
    embed_hidden: int = 128
    forecast_hidden: int = 128
    T: int = 30
    future_frames: int = 10
    in_features: int = 4
    mask_ratio: float = 0.5
    ttt_steps: int = 5
    ttt_lr: float = 0.01
    forecast_weight: float = 1.0
    history_weight: float = 1.0
    future_weight: float = 1.0

    def __post_init__(self) -> None:
        Checker(self, "T4PConfig.").types()  # integers, finite numbers, booleans
        for name in ("d_model", "heads", "layers", "decoder_layers", "ffn_dim", "embed_hidden",
                     "forecast_hidden", "T", "future_frames"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"T4PConfig.{name} must be an int >= 1, got {value!r}")
        if isinstance(self.ttt_steps, bool) or not isinstance(self.ttt_steps, int) or self.ttt_steps < 0:
            raise ValueError(f"T4PConfig.ttt_steps must be an int >= 0, got {self.ttt_steps!r}")
        if self.d_model % self.heads != 0:
            raise ValueError(f"T4PConfig.heads ({self.heads}) must divide d_model ({self.d_model})")
        if self.in_features != 4:
            raise ValueError(f"T4PConfig.in_features must be 4 ([px, py, vx, vy]), got {self.in_features!r}")
        if not self.future_frames < self.T:
            raise ValueError(
                f"T4PConfig.future_frames={self.future_frames} must be < T={self.T} "
                "(the window's first T - future_frames frames are the history)"
            )
        if not 0.0 < float(self.mask_ratio) < 1.0:
            raise ValueError(
                f"T4PConfig.mask_ratio={self.mask_ratio!r} must be in (0, 1), exclusive: the fraction "
                "of actors whose history is hidden (0 or 1 would hide every future or every history)"
            )
        if not float(self.ttt_lr) > 0.0:
            raise ValueError(f"T4PConfig.ttt_lr={self.ttt_lr!r} must be > 0")
        for name in ("forecast_weight", "history_weight", "future_weight"):
            if not float(getattr(self, name)) >= 0.0:
                raise ValueError(f"T4PConfig.{name}={getattr(self, name)!r} must be >= 0")

    @property
    def history_frames(self) -> int:
        """``T_h = T - future_frames``."""
        return self.T - self.future_frames


class _Block(nn.Module):
    """Pre-norm transformer block over the tokens of a scene: ``x [M, S, d]`` -> ``[M, S, d]``."""

    def __init__(self, d: int, heads: int, ffn_dim: int):
        super().__init__()
        self.norm1 = nn.LayerNorm(d)
        self.attn = _MaskedAttention(d, heads, 0.0)
        self.norm2 = nn.LayerNorm(d)
        self.mlp = nn.Sequential(nn.Linear(d, ffn_dim), nn.GELU(), nn.Linear(ffn_dim, d))

    def forward(self, x: torch.Tensor, bias: torch.Tensor, has_key: torch.Tensor) -> torch.Tensor:
        y = self.norm1(x)
        x = x + self.attn(y, y, bias, has_key)
        return x + self.mlp(self.norm2(x))


def _mlp(d_in: int, hidden: int, d_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(d_in, hidden), nn.GELU(), nn.Linear(hidden, d_out))


class Scene(NamedTuple):
    """Per-actor inputs and targets of ``M`` scenes (``A`` slots; positions in metres).

    ``hist_in`` ``[M, A, T_h * 5]`` and ``fut_in`` ``[M, A, T_f * 3]`` (None for a history-only
    scene): the flattened token inputs; ``anchor`` ``[M, A, 4]`` (metres, m/s);
    ``has_hist`` / ``has_fut`` ``[M, A]``: the part has a valid frame; ``hist_rel`` ``[M, A, T_h, 2]``
    and ``fut_rel`` ``[M, A, T_f, 2]``: positions minus the anchor's; ``hist_valid`` / ``fut_valid``:
    their frame masks.
    """

    hist_in: torch.Tensor
    fut_in: torch.Tensor | None
    anchor: torch.Tensor
    has_hist: torch.Tensor
    has_fut: torch.Tensor
    hist_rel: torch.Tensor
    hist_valid: torch.Tensor
    fut_rel: torch.Tensor | None
    fut_valid: torch.Tensor | None


def random_visibility(has_hist: torch.Tensor, has_fut: torch.Tensor, mask_ratio: float,
                      generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """T4P's actor-level masking: which history and future tokens the encoder sees.

    Of the ``n`` actors of a scene with both parts (``has_hist & has_fut`` ``[M, A]``), a random
    ``floor((1 - mask_ratio) * n)`` show their future and hide their history; every other actor
    shows its history (if it has one) and hides its future. Returns ``(hist_visible,
    fut_visible)`` ``[M, A]`` bool: no actor shows both parts.

    Examples:
        >>> has = torch.ones(1, 4, dtype=torch.bool)
        >>> h, f = random_visibility(has, has, 0.5, torch.Generator().manual_seed(0))
        >>> int(f.sum()), bool((h & f).any()), bool((h | f).all())
        (2, False, True)
    """
    both = has_hist & has_fut
    noise = torch.rand(both.shape, generator=generator, device="cpu").to(both.device)
    noise = noise.masked_fill(~both, 2.0)  # eligible actors first, in random order
    rank = noise.argsort(-1).argsort(-1)  # [M, A]: 0 for the smallest noise
    keep = torch.floor(both.sum(-1, keepdim=True) * (1.0 - float(mask_ratio)))
    fut_visible = both & (rank < keep)
    return has_hist & ~fut_visible, fut_visible


class T4PEncoder(nn.Module):
    """T4P-style encoder (see the module docstring): ``forward(history, mask) -> z``.

    Args:
        config: a :class:`T4PConfig` (default sizes when omitted).
        **overrides: fields of :class:`T4PConfig` to override (``T4PEncoder(d_model=32)``).

    Shapes: ``history`` ``[*, A, T, 4]`` (``[px, py, vx, vy]``, one shared frame per scene),
    ``mask`` ``[*, A, T]`` bool -> ``z`` ``[*, A, d_model]`` (0 for a slot without a valid frame
    in the latest ``T_h`` frames). Equivariant to the order of the ``A`` slots.

    Attributes:
        out_dim: ``d_model``; ``T``: the window length; ``config``: the :class:`T4PConfig`.

    Examples:
        >>> import torch
        >>> enc = T4PEncoder(d_model=16, heads=2, layers=1, T=6, future_frames=2, ttt_steps=2).eval()
        >>> history, mask = torch.randn(3, 5, 6, 4), torch.ones(3, 5, 6, dtype=torch.bool)
        >>> enc(history, mask).shape, enc.out_dim
        (torch.Size([3, 5, 16]), 16)
        >>> enc.reconstruct_window(history, mask).shape      # positions, T frames
        torch.Size([3, 5, 6, 2])
    """

    def __init__(self, config: T4PConfig | None = None, **overrides):
        super().__init__()
        if config is None:
            config = T4PConfig(**overrides)
        elif overrides:
            config = T4PConfig(**{**asdict(config), **overrides})
        self.config = config
        self.out_dim = config.d_model
        self.T = config.T
        d, th, tf = config.d_model, config.history_frames, config.future_frames
        #: [position scale (m), velocity scale (m/s)] dividing the inputs
        self.register_buffer("feature_scale", torch.ones(2))
        self.hist_embed = _mlp(th * 5, config.embed_hidden, d)
        self.future_embed = _mlp(tf * 3, config.embed_hidden, d)
        self.pos_embed = _mlp(4, d, d)
        self.type_token = nn.Parameter(torch.randn(d) * 0.02)  # the one actor type
        self.blocks = nn.ModuleList(_Block(d, config.heads, config.ffn_dim) for _ in range(config.layers))
        self.norm = nn.LayerNorm(d)
        self.decoder_embed = nn.Linear(d, d)
        self.decoder_pos_embed = _mlp(4, d, d)
        self.history_mask_token = nn.Parameter(torch.randn(d) * 0.02)
        self.future_mask_token = nn.Parameter(torch.randn(d) * 0.02)
        self.decoder_blocks = nn.ModuleList(
            _Block(d, config.heads, config.ffn_dim) for _ in range(config.decoder_layers))
        self.decoder_norm = nn.LayerNorm(d)
        self.history_pred = nn.Linear(d, th * 2)
        self.future_pred = nn.Linear(d, tf * 2)
        self.forecast_head = _mlp(d, config.forecast_hidden, tf * 2)

    # ------------------------------------------------------------------ inputs
    def set_feature_scale(self, position: float, velocity: float) -> None:
        """Set the input scales (metres, m/s), e.g. the train split's standard deviations."""
        if not (position > 0 and velocity > 0):
            raise ValueError(f"T4PEncoder.set_feature_scale: scales must be > 0, got {position}, {velocity}")
        self.feature_scale.copy_(torch.tensor([float(position), float(velocity)]))

    def _check_inputs(self, history: torch.Tensor, mask: torch.Tensor) -> None:
        if history.ndim < 3 or history.shape[-1] != 4 or history.shape[-2] != self.T:
            raise ValueError(f"T4PEncoder: history must have shape [*, A, T={self.T}, 4], got {list(history.shape)}")
        if mask.shape != history.shape[:-1]:
            raise ValueError(
                f"T4PEncoder: mask must have shape {list(history.shape[:-1])} (history's [*, A, T]), "
                f"got {list(mask.shape)}")

    def _scene(self, history: torch.Tensor, mask: torch.Tensor, with_future: bool) -> Scene:
        """Token inputs of ``M`` windows ``[M, A, T, 4]``: split at ``T_h`` (``with_future``) or
        the latest ``T_h`` frames as a history-only scene."""
        th = self.config.history_frames
        dtype = self.type_token.dtype
        x, valid = history.to(dtype), mask.to(torch.bool)
        if with_future:
            hx, hv, fx, fv = x[..., :th, :], valid[..., :th], x[..., th:, :], valid[..., th:]
        else:
            hx, hv, fx, fv = x[..., -th:, :], valid[..., -th:], None, None
        t_idx = torch.arange(th, device=x.device)
        last = torch.where(hv, t_idx, -1).amax(-1)  # [M, A] last valid history frame
        has_hist = last >= 0
        anchor = hx.gather(-2, last.clamp_min(0)[..., None, None].expand(*last.shape, 1, 4)).squeeze(-2)
        if fx is not None:
            tf_idx = torch.arange(fx.shape[-2], device=x.device)
            first = torch.where(fv, tf_idx, fx.shape[-2]).amin(-1)
            has_fut = first < fx.shape[-2]
            fut_anchor = fx.gather(-2, first.clamp_max(fx.shape[-2] - 1)[..., None, None]
                                   .expand(*first.shape, 1, 4)).squeeze(-2)
            anchor = torch.where(has_hist[..., None], anchor, fut_anchor)  # future-only actors
        else:
            has_fut = torch.zeros_like(has_hist)
        present = has_hist | has_fut
        anchor = anchor * present[..., None].to(dtype)
        pos_scale, vel_scale = self.feature_scale[0], self.feature_scale[1]

        def rel(part: torch.Tensor, part_valid: torch.Tensor) -> torch.Tensor:
            return (part[..., :2] - anchor[..., None, :2]) * part_valid[..., None].to(dtype)

        hist_rel = rel(hx, hv)
        hv_f = hv[..., None].to(dtype)
        hist_in = torch.cat([hist_rel / pos_scale, hx[..., 2:] * hv_f / vel_scale, hv_f], -1).flatten(-2)
        fut_in = fut_rel = None
        if fx is not None:
            fut_rel = rel(fx, fv)
            fut_in = torch.cat([fut_rel / pos_scale, fv[..., None].to(dtype)], -1).flatten(-2)
        return Scene(hist_in, fut_in, anchor, has_hist, has_fut, hist_rel, hv, fut_rel, fv)

    def _anchor_features(self, anchor: torch.Tensor) -> torch.Tensor:
        return torch.cat([anchor[..., :2] / self.feature_scale[0], anchor[..., 2:] / self.feature_scale[1]], -1)

    # ------------------------------------------------------------------ network
    @staticmethod
    def _attention_masks(keys: torch.Tensor, length: int, dtype) -> tuple[torch.Tensor, torch.Tensor]:
        """``keys`` ``[M, S]`` (tokens that may be attended to) -> ``(bias [M, 1, 1, S], has_key
        [M, S, 1])``; a scene without any key gets a finite bias and a zero attention update."""
        zero = torch.zeros((), dtype=dtype, device=keys.device)
        neg_inf = torch.tensor(float("-inf"), dtype=dtype, device=keys.device)
        any_key = keys.any(-1, keepdim=True)  # [M, 1]
        bias = torch.where(keys | ~any_key, zero, neg_inf)[:, None, None, :]
        return bias, any_key[:, :, None].expand(-1, length, 1)

    def _shown(self, scene: Scene, tokens: torch.Tensor | None, hist_visible: torch.Tensor,
               fut_visible: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The encoder's input: one token per actor, ``[M, A, d]``, its history token where
        ``hist_visible``, its future token where ``fut_visible`` (never both; T4P drops hidden
        tokens before the encoder, so each actor enters with the one part it shows), and the
        ``[M, A]`` mask of actors that show a part (the attention keys)."""
        actor = self.type_token if tokens is None else tokens.to(self.type_token.dtype)
        x = self.hist_embed(scene.hist_in)
        if scene.fut_in is not None and bool(fut_visible.any()):
            x = torch.where(fut_visible[..., None], self.future_embed(scene.fut_in), x)
        x = x + self.pos_embed(self._anchor_features(scene.anchor)) + actor
        return x, hist_visible | fut_visible

    def _encode_tokens(self, x: torch.Tensor, visible: torch.Tensor) -> torch.Tensor:
        """Scene transformer over the ``visible`` ``[M, A]`` tokens of ``x`` ``[M, A, d]``; the
        rows of the other slots are computed but never read (no one attends to them)."""
        bias, has_key = self._attention_masks(visible, x.shape[1], x.dtype)
        for block in self.blocks:
            x = block(x, bias, has_key)
        return self.norm(x)

    def _decode(self, encoded: torch.Tensor, scene: Scene, hist_visible: torch.Tensor,
                fut_visible: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """MAE decoder: the encoded shown tokens ``[M, A, d]`` -> ``(hist_hat [M, A, T_h, 2],
        fut_hat [M, A, T_f, 2])`` relative to the anchor, in metres. The decoder runs over ``2A``
        slots (every actor's history, then its future); the part an actor does not show is a
        mask token."""
        cfg = self.config
        x = self.decoder_embed(encoded)
        x = torch.cat([torch.where(hist_visible[..., None], x, self.history_mask_token),
                       torch.where(fut_visible[..., None], x, self.future_mask_token)], 1)
        x = x + self.decoder_pos_embed(self._anchor_features(scene.anchor)).repeat(1, 2, 1)
        bias, has_key = self._attention_masks(torch.cat([scene.has_hist, scene.has_fut], -1), x.shape[1], x.dtype)
        for block in self.decoder_blocks:
            x = block(x, bias, has_key)
        x = self.decoder_norm(x)
        a, scale = scene.has_hist.shape[-1], self.feature_scale[0]
        hist_hat = self.history_pred(x[:, :a]).unflatten(-1, (cfg.history_frames, 2)) * scale
        fut_hat = self.future_pred(x[:, a:]).unflatten(-1, (cfg.future_frames, 2)) * scale
        return hist_hat, fut_hat

    def _mae(self, scene: Scene, tokens: torch.Tensor | None, hist_visible: torch.Tensor,
             fut_visible: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One MAE pass: encode the shown parts, decode every part (relative to the anchor)."""
        encoded = self._encode_tokens(*self._shown(scene, tokens, hist_visible, fut_visible))
        return self._decode(encoded, scene, hist_visible, fut_visible)

    def _forecast(self, encoded_hist: torch.Tensor) -> torch.Tensor:
        """``[M, A, d]`` history-only encodings -> ``[M, A, T_f, 2]`` futures (metres, rel. anchor)."""
        return self.forecast_head(encoded_hist).unflatten(-1, (self.config.future_frames, 2)) * self.feature_scale[0]

    # ------------------------------------------------------------------ pretext
    @staticmethod
    def _scene_l1(pred: torch.Tensor, target: torch.Tensor, frames: torch.Tensor, select: torch.Tensor) -> torch.Tensor:
        """Per-scene mean L1 (metres, over both coordinates) over the valid ``frames`` ``[M, A, L]``
        of the actors ``select`` ``[M, A]`` -> ``[M]`` (0 for a scene with none)."""
        err = (pred - target).abs()
        weight = (frames & select[..., None]).to(err.dtype)[..., None]
        count = weight.sum((1, 2, 3)) * 2
        return (err * weight).sum((1, 2, 3)) / count.clamp_min(1.0)

    def _flat(self, history: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        self._check_inputs(history, mask)
        a, t, f = history.shape[-3:]
        return history.reshape(-1, a, t, f), mask.reshape(-1, a, t)

    def _pretext_terms(self, scene: Scene, tokens: torch.Tensor | None,
                       hidden: tuple[torch.Tensor, torch.Tensor] | None) -> dict[str, torch.Tensor]:
        """Per-scene ``[M]`` losses: ``forecast`` (history-only pass) and the reconstruction of
        the hidden histories / futures. ``hidden``: ``(hist_visible, fut_visible)`` of one MAE
        pass; None: the deterministic pair of passes (every future hidden, every history hidden)."""
        none = torch.zeros_like(scene.has_fut)
        enc_hist = self._encode_tokens(*self._shown(scene, tokens, scene.has_hist, none))
        terms = {"forecast": self._scene_l1(self._forecast(enc_hist), scene.fut_rel, scene.fut_valid,
                                            scene.has_fut & scene.has_hist)}
        if hidden is None:
            _, fut_hat = self._decode(enc_hist, scene, scene.has_hist, none)
            hist_hat, _ = self._mae(scene, tokens, none, scene.has_fut)
            hist_hidden, fut_hidden = scene.has_hist, scene.has_fut
        else:
            hist_visible, fut_visible = hidden
            hist_hat, fut_hat = self._mae(scene, tokens, hist_visible, fut_visible)
            hist_hidden, fut_hidden = scene.has_hist & ~hist_visible, scene.has_fut & ~fut_visible
        terms["history"] = self._scene_l1(hist_hat, scene.hist_rel, scene.hist_valid, hist_hidden)
        terms["future"] = self._scene_l1(fut_hat, scene.fut_rel, scene.fut_valid, fut_hidden)
        cfg = self.config
        terms["objective"] = (cfg.forecast_weight * terms["forecast"] + cfg.history_weight * terms["history"]
                              + cfg.future_weight * terms["future"])
        return terms

    def pretext_loss(self, history: torch.Tensor, mask: torch.Tensor,
                     generator: torch.Generator | None = None) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Pre-training loss of ``M`` windows ``[M, A, T, 4]`` / ``[M, A, T]`` with one random
        T4P masking (:func:`random_visibility`) and the type token for every actor. Returns
        ``(objective, terms)``: scalars, means over scenes (``forecast``, ``history``, ``future``,
        ``objective``)."""
        history, mask = self._flat(history, mask)
        scene = self._scene(history, mask, with_future=True)
        hidden = random_visibility(scene.has_hist, scene.has_fut, self.config.mask_ratio, generator)
        terms = {k: v.mean() for k, v in self._pretext_terms(scene, None, hidden).items()}
        return terms["objective"], terms

    def window_loss(self, history: torch.Tensor, mask: torch.Tensor,
                    tokens: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """The deterministic pretext loss of each window (validation objective and test-time
        loss): forecast + every history hidden + every future hidden; ``[*]`` per term."""
        batch = history.shape[:-3]
        history, mask = self._flat(history, mask)
        tokens = None if tokens is None else tokens.reshape(-1, *tokens.shape[-2:])
        terms = self._pretext_terms(self._scene(history, mask, with_future=True), tokens, None)
        return {k: v.reshape(batch) for k, v in terms.items()}

    # ------------------------------------------------------------------ test time
    def initial_tokens(self, history: torch.Tensor) -> torch.Tensor:
        """``[*, A, d]``: every actor's token set to the type token (the memory's start)."""
        return self.type_token.detach().expand(*history.shape[:-2], self.out_dim).clone()

    def adapt(self, history: torch.Tensor, mask: torch.Tensor, tokens: torch.Tensor | None = None,
              steps: int | None = None, lr: float | None = None) -> torch.Tensor:
        """Test-time training of the actor tokens on the windows (see the module docstring).

        ``tokens`` ``[*, A, d]`` to start from (default :meth:`initial_tokens`); ``steps`` /
        ``lr`` default to ``ttt_steps`` / ``ttt_lr``. Returns the adapted tokens (detached). The
        module's parameters and their ``.grad`` are left untouched. Works under ``torch.no_grad``
        (not under ``torch.inference_mode``).
        """
        self._check_inputs(history, mask)
        steps = self.config.ttt_steps if steps is None else int(steps)
        lr = self.config.ttt_lr if lr is None else float(lr)
        start = self.initial_tokens(history) if tokens is None else tokens.detach().clone()
        if start.shape != (*history.shape[:-2], self.out_dim):
            raise ValueError(f"T4PEncoder.adapt: tokens must be {[*history.shape[:-2], self.out_dim]}, "
                             f"got {list(start.shape)}")
        if steps == 0:
            return start
        flat_h, flat_m = self._flat(history, mask)
        scene = self._scene(flat_h, flat_m, with_future=True)
        token = start.reshape(-1, *start.shape[-2:]).to(self.type_token.dtype).requires_grad_(True)
        optimizer = torch.optim.Adam([token], lr=lr)
        with torch.enable_grad():
            for _ in range(steps):
                loss = self._pretext_terms(scene, token, None)["objective"].sum()
                (grad,) = torch.autograd.grad(loss, [token])
                token.grad = grad
                optimizer.step()
        return token.detach().reshape(start.shape).to(start.dtype)

    # ------------------------------------------------------------------ outputs
    def encode(self, history: torch.Tensor, mask: torch.Tensor, tokens: torch.Tensor | None = None) -> torch.Tensor:
        """The representation with the given actor tokens ``[*, A, d]`` (None: the type token):
        ``[*, A, d]``, the scene transformer's output at each actor's history token of the
        latest ``T_h`` frames (0 where the actor has no valid frame there)."""
        batch = history.shape[:-3]
        history, mask = self._flat(history, mask)
        tokens = None if tokens is None else tokens.reshape(-1, *tokens.shape[-2:])
        scene = self._scene(history, mask, with_future=False)
        z = self._encode_tokens(*self._shown(scene, tokens, scene.has_hist, torch.zeros_like(scene.has_hist)))
        z = z * scene.has_hist[..., None].to(z.dtype)
        return z.reshape(*batch, *z.shape[1:])

    def forward(self, history: torch.Tensor, mask: torch.Tensor, tokens: torch.Tensor | None = None) -> torch.Tensor:
        """``history`` ``[*, A, T, 4]``, ``mask`` ``[*, A, T]`` -> ``z`` ``[*, A, d_model]``:
        :meth:`adapt` (``ttt_steps`` steps from ``tokens`` or the type token), then :meth:`encode`."""
        self._check_inputs(history, mask)
        if self.config.ttt_steps > 0:
            tokens = self.adapt(history, mask, tokens)
        return self.encode(history, mask, tokens)

    def mae_reconstruct(self, history: torch.Tensor, mask: torch.Tensor, hist_visible: torch.Tensor,
                        fut_visible: torch.Tensor, tokens: torch.Tensor | None = None) -> torch.Tensor:
        """One MAE pass with the given visibility ``[*, A]`` (at most one part per actor, e.g.
        from :func:`random_visibility`; a part the actor lacks is never shown): ``[*, A, T, 2]``
        decoded positions in the input frame, the first ``T_h`` frames from the history slot and
        the last ``T_f`` from the future slot (meaningful where that part was hidden)."""
        batch = history.shape[:-3]
        history, mask = self._flat(history, mask)
        tokens = None if tokens is None else tokens.reshape(-1, *tokens.shape[-2:])
        scene = self._scene(history, mask, with_future=True)
        hist_visible = hist_visible.reshape(scene.has_hist.shape).to(torch.bool) & scene.has_hist
        fut_visible = fut_visible.reshape(scene.has_fut.shape).to(torch.bool) & scene.has_fut
        if bool((hist_visible & fut_visible).any()):
            raise ValueError("T4PEncoder.mae_reconstruct: an actor may show its history or its future, not both")
        hist_hat, fut_hat = self._mae(scene, tokens, hist_visible, fut_visible)
        out = torch.cat([hist_hat, fut_hat], -2) + scene.anchor[..., None, :2]
        return out.reshape(*batch, *out.shape[1:])

    def reconstruct_window(self, history: torch.Tensor, mask: torch.Tensor,
                           tokens: torch.Tensor | None = None) -> torch.Tensor:
        """T4P's own reconstruction of the windows, ``[*, A, T, 2]`` positions in the input
        frame: the first ``T_h`` frames decoded with every history hidden (from the futures and
        the anchors), the last ``T_f`` with every future hidden (from the histories)."""
        shape = history.shape[:-2]
        everyone, no_one = torch.ones(shape, dtype=torch.bool, device=history.device), torch.zeros(
            shape, dtype=torch.bool, device=history.device)
        from_futures = self.mae_reconstruct(history, mask, no_one, everyone, tokens)
        from_histories = self.mae_reconstruct(history, mask, everyone, no_one, tokens)
        th = self.config.history_frames
        return torch.cat([from_futures[..., :th, :], from_histories[..., th:, :]], -2)

    def forecast(self, history: torch.Tensor, mask: torch.Tensor, tokens: torch.Tensor | None = None) -> torch.Tensor:
        """The forecasting head on the windows' first ``T_h`` frames: ``[*, A, T_f, 2]`` positions
        of the last ``T_f`` frames in the input frame (0 for an actor without a history frame)."""
        batch = history.shape[:-3]
        history, mask = self._flat(history, mask)
        tokens = None if tokens is None else tokens.reshape(-1, *tokens.shape[-2:])
        scene = self._scene(history, mask, with_future=True)
        enc = self._encode_tokens(*self._shown(scene, tokens, scene.has_hist, torch.zeros_like(scene.has_fut)))
        out = (self._forecast(enc) + scene.anchor[..., None, :2]) * scene.has_hist[..., None, None].to(enc.dtype)
        return out.reshape(*batch, *out.shape[1:])
