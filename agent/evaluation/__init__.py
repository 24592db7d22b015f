"""Test and evaluation: flight records, robustness metrics, reports, campaigns."""

from .metrics import RuleMetrics, RunMetrics, aggregate, flight_metrics, rule_metrics
from .record import Record, Recorder, RecordError, load_record

__all__ = [
    "Record",
    "RecordError",
    "Recorder",
    "RuleMetrics",
    "RunMetrics",
    "aggregate",
    "flight_metrics",
    "load_record",
    "rule_metrics",
]
