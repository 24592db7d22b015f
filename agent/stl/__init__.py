"""Signal Temporal Logic: parser, offline robustness, online interval monitor, diagnosis.

Pure package (numpy, lark). Syntax and semantics: shared/DESIGN.md, "Key contracts".
"""

from .diagnosis import Violation, violations
from .offline import SignalError, robustness
from .online import OnlineMonitor, Verdict
from .parser import STLSyntaxError, parse
from .syntax import (
    Always,
    And,
    Const,
    Eventually,
    Formula,
    Implies,
    Not,
    Or,
    Pred,
    Until,
    signals_of,
    unbounded_memory,
)

__all__ = [
    "Always",
    "And",
    "Const",
    "Eventually",
    "Formula",
    "Implies",
    "Not",
    "OnlineMonitor",
    "Or",
    "Pred",
    "STLSyntaxError",
    "SignalError",
    "Until",
    "Verdict",
    "Violation",
    "parse",
    "robustness",
    "signals_of",
    "unbounded_memory",
    "violations",
]
