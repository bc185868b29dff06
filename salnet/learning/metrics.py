"""Where the learners' per-iteration scalars go: an injected metrics sink.

The learners (:func:`salnet.learning.learn` and every function under it) never hold a
``SummaryWriter``; they take ``metrics=``, any object with ``record(tag, value, step)``
(imitation's logger pattern). The tags are grouped by prefix: ``train/objective``,
``train/grad_norm``, ``train/seconds``, ``train/theta_{k}``, ``train/lambda_{k}``, and
``train_fit{i}/*`` for fit ``i > 0`` of restarts / ``l2`` candidates.

Example:
    >>> from salnet.learning.metrics import ListMetrics
    >>> sink = ListMetrics()
    >>> sink.record("train/objective", 1.5, 1)
    >>> sink.records
    [('train/objective', 1.5, 1)]
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

__all__ = ["ListMetrics", "Metrics", "NullMetrics", "TensorBoardMetrics", "as_metrics"]


@runtime_checkable
class Metrics(Protocol):
    """A sink for scalar metrics: ``record(tag, value, step)``."""

    def record(self, tag: str, value: float, step: int) -> None:
        """Records ``value`` under ``tag`` at iteration ``step``."""


class NullMetrics:
    """Records nothing (the default)."""

    def record(self, tag: str, value: float, step: int) -> None:
        """Does nothing."""


class ListMetrics:
    """Keeps every record in :attr:`records` as ``(tag, value, step)`` (for tests and notebooks)."""

    def __init__(self) -> None:
        self.records: list[tuple[str, float, int]] = []

    def record(self, tag: str, value: float, step: int) -> None:
        """Appends ``(tag, value, step)``."""
        self.records.append((tag, value, step))


class TensorBoardMetrics:
    """Writes every record as a TensorBoard scalar: ``writer.add_scalar(tag, value, step)``.

    Args:
        writer: a ``torch.utils.tensorboard.SummaryWriter`` (or anything with ``add_scalar``).
    """

    def __init__(self, writer: Any) -> None:
        if not callable(getattr(writer, "add_scalar", None)):
            raise TypeError(
                f"writer: expected a SummaryWriter (with add_scalar), got {type(writer).__name__}"
            )
        self.writer = writer

    def record(self, tag: str, value: float, step: int) -> None:
        """``writer.add_scalar(tag, value, step)``."""
        self.writer.add_scalar(tag, value, step)


def as_metrics(metrics: Metrics | None = None, writer: Any = None) -> Metrics | None:
    """The sink the learners write to: ``metrics``, or ``writer`` wrapped in
    :class:`TensorBoardMetrics`; ``None`` when nothing is to be recorded (no sink, or a
    :class:`NullMetrics`), so the learners skip collecting the scalars at all.

    Raises:
        TypeError: for both ``metrics`` and ``writer``, or a ``metrics`` without ``record``.
    """
    if metrics is not None and writer is not None:
        raise TypeError(
            "metrics, writer: give one sink (writer=SummaryWriter is wrapped into "
            "TensorBoardMetrics(writer)), not both"
        )
    if writer is not None:
        return TensorBoardMetrics(writer)
    if metrics is None or isinstance(metrics, NullMetrics):
        return None
    if not isinstance(metrics, Metrics):
        raise TypeError(
            f"metrics: expected an object with record(tag, value, step), got "
            f"{type(metrics).__name__}"
        )
    return metrics
