"""unipose9d: category-agnostic 9D object pose (rotation, translation, metric box size) from one
RGB-D frame, its intrinsics and instance masks, on the CPU.

    import unipose9d
    est = unipose9d.Estimator()                      # the shipped default weights
    for e in est.estimate(rgb, depth, K, masks, seed=0):
        print(e.ok, e.translation, e.size)

See docs/EMBEDDING.md in the repository for the full guide.
"""

from ._unipose9d import (
    Estimate,
    Estimator,
    __version__,
    read_depth,
    read_intrinsics,
    read_mask,
    read_rgb,
)

__all__ = [
    "Estimate",
    "Estimator",
    "__version__",
    "read_depth",
    "read_intrinsics",
    "read_mask",
    "read_rgb",
]
