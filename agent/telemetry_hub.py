"""Fan-out of typed telemetry: one broadcast per stream, any number of consumers. Shared by
the MAVSDK vehicle and the in-process simulated vehicle."""

from __future__ import annotations

from collections.abc import AsyncIterator

from .channels import Broadcast
from .link import (
    AttitudeSample,
    BatterySample,
    RangeSample,
    StateSample,
    StatusSample,
    StatusText,
)


class TelemetryHub:
    def __init__(self) -> None:
        self._state: Broadcast[StateSample] = Broadcast()
        self._attitude: Broadcast[AttitudeSample] = Broadcast()
        self._battery: Broadcast[BatterySample] = Broadcast()
        self._status: Broadcast[StatusSample] = Broadcast()
        self._texts: Broadcast[StatusText] = Broadcast()
        self._range: Broadcast[RangeSample] = Broadcast()

    def states(self) -> AsyncIterator[StateSample]:
        return self._state.subscribe()

    def attitudes(self) -> AsyncIterator[AttitudeSample]:
        return self._attitude.subscribe()

    def batteries(self) -> AsyncIterator[BatterySample]:
        return self._battery.subscribe()

    def statuses(self) -> AsyncIterator[StatusSample]:
        return self._status.subscribe(latest=True)

    def status_texts(self) -> AsyncIterator[StatusText]:
        return self._texts.subscribe()

    def ranges(self) -> AsyncIterator[RangeSample]:
        """The downward distance sensor, where the vehicle has one (else never a sample)."""
        return self._range.subscribe()
