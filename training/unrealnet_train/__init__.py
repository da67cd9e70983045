"""Training package of UNRealNet for the `unrealnet` traversability service.

Modules (frames and units are stated in each):

* `pillars`: the network's input, PointPillars-style per-point features on the
  140 x 140 x 5 cm grid (bit-for-bit the Rust `core::pillar`).
* `data`: reader of the shards `unrealnet datagen` writes, a torch Dataset and
  the batch collate.
* `model`: UNRealNet (PointNet + cell-wise max pool + UNet, Gaussian heads).
* `loss`: the masked Gaussian negative log-likelihood of the paper.
* `train`: `python -m unrealnet_train.train ...`.
* `export`: `python -m unrealnet_train.export ...` (single-file ONNX + metadata).
"""

__version__ = "0.1.0"

#: The seven label features, in shard / model output order, with units.
FEATURES = (
    ("terrain", "m"),
    ("elevation", "m"),
    ("step", "m"),
    ("local_slope", "rad"),
    ("local_rough", "m"),
    ("slope", "rad"),
    ("rough", "m"),
)
FEATURE_NAMES = tuple(n for n, _ in FEATURES)
FEATURE_COUNT = len(FEATURES)
