"""The GAP loss's term names and the paper's settings (§III-C), without PyTorch: the run
config and ``gap-pretrain``'s arguments take their defaults from here."""

PAPER_TERMS = ("center", "spread", "div")
#: every term the loss knows: the paper's three and ``cover`` (this library's, off by
#: default), which asks the keypoints to lie on the mask and to cover its shape
GAP_TERMS = (*PAPER_TERMS, "cover")
# the paper's settings (§III-C): term weights, the minimum keypoint spacing and the spread
# target scale; ``cover``'s weight is ours (its squared distances are of the centre term's size)
DEFAULT_WEIGHTS = {"center": 0.3, "spread": 0.5, "div": 2.0, "cover": 1.0}
DEFAULT_DELTA_MIN = 0.15
DEFAULT_SPREAD_SCALE = 0.8
