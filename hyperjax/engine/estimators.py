"""The estimation point of the step: what the controller is given in place of the state.

An estimator is a part with ``init(scenario, ctx) -> state`` and ``estimate(state, y, u, scenario,
ctx, k) -> (x_hat [n], state)``: y is the measurement after the measurement channels, u the
input computed at the previous step (an observer's model input). Registered in ``ESTIMATORS``
by name.

``state``: the controller is fed the measured state itself (y = x plus the measurement
channels' noise and quantisation), the loop every study simulated so far.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar


@dataclass(frozen=True)
class Estimator:
    """Base class: the map from measurements to the state the controller uses."""

    name: ClassVar[str]

    def init(self, sc, ctx):
        return ()

    def estimate(self, state, y, u, sc, ctx, k):
        raise NotImplementedError


@dataclass(frozen=True)
class MeasuredState(Estimator):
    """The measured state, unchanged (full-state feedback)."""

    name = "state"

    def estimate(self, state, y, u, sc, ctx, k):
        return y, state


ESTIMATORS: dict[str, Estimator] = {e.name: e for e in (MeasuredState(),)}

__all__ = ["ESTIMATORS", "Estimator", "MeasuredState"]
