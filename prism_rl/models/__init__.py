"""Networks of prism-rl: the PRISM encoder (and, from ``height``, the HEIGHT actor-critic)."""

from prism_rl.models.encoder import PrismEncoder, PrismEncoderConfig
from prism_rl.models.standardized import StandardizedEncoder

__all__ = ["PrismEncoder", "PrismEncoderConfig", "StandardizedEncoder"]
from prism_rl.models.height import HeightActorCritic, HeightConfig, make_height_actor_critic  # noqa: E402,F401
