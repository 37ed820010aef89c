"""Comparison with ground truth: alignment of clocks (:mod:`windcli.compare.align`)."""

from windcli.compare.align import (
    AlignedTruth,
    LagEstimate,
    align_truth,
    estimate_lag,
    interpolate,
    truth_time_shift,
)

__all__ = [
    "AlignedTruth",
    "LagEstimate",
    "align_truth",
    "estimate_lag",
    "interpolate",
    "truth_time_shift",
]
