"""Training objectives as TorchRL loss modules (loaded on first use, :mod:`gap_rl._lazy`)."""

from gap_rl._lazy import lazy_exports

_OWNERS = {
    "DiffusionPolicyLoss": "diffusion",
    "GAPLoss": "gap",
    "GAP_TERMS": "gap_defaults",
    "PAPER_TERMS": "gap_defaults",
}
__all__ = sorted(_OWNERS)
__getattr__, __dir__ = lazy_exports(__name__, _OWNERS)
