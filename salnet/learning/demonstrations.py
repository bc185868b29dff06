"""Moved to :mod:`salnet.model.demonstrations` (demonstrations sit below learning); kept for imports."""

from salnet.model.demonstrations import COMPLETIONS, REDUCTIONS, Demonstration

__all__ = ["COMPLETIONS", "REDUCTIONS", "Demonstration"]
