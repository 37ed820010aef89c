"""Comparison with ground truth: clocks (:mod:`~windcli.compare.align`), metrics
(:mod:`~windcli.compare.metrics`), the comparison itself (:mod:`~windcli.compare.core`,
:func:`compare`), reports (:mod:`~windcli.compare.report`) and plots
(:mod:`~windcli.compare.plot`)."""

from windcli.compare.align import (
    AlignedTruth,
    LagEstimate,
    align_truth,
    estimate_lag,
    interpolate,
    truth_shift,
    truth_time_shift,
)
from windcli.compare.core import (
    Comparison,
    Estimates,
    Row,
    compare,
    read_estimates,
    read_truth,
)
from windcli.compare.metrics import (
    DIRECTION_MIN_SPEED,
    angle_difference,
    block_means,
    wind_metrics,
    windowed_metrics,
)
from windcli.compare.report import aligned_table, format_table, to_csv, to_json, write_aligned

__all__ = [
    "DIRECTION_MIN_SPEED",
    "AlignedTruth",
    "Comparison",
    "Estimates",
    "LagEstimate",
    "Row",
    "align_truth",
    "aligned_table",
    "angle_difference",
    "block_means",
    "compare",
    "estimate_lag",
    "format_table",
    "interpolate",
    "read_estimates",
    "read_truth",
    "to_csv",
    "to_json",
    "truth_shift",
    "truth_time_shift",
    "wind_metrics",
    "windowed_metrics",
    "write_aligned",
]
