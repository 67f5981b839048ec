"""When to resend: one policy for every transfer, its clock injectable.

The MAVLink mission protocol resends after 1.5 s without an answer, at most 5 times. On a
link whose round trip is 1 ms that wait is 1500 times what a lost message needs: the
policy follows the measured round trip, TCP style: the resend timeout is the smoothed round
trip plus four times its variation, at least :data:`FLOOR_S` and at most the protocol's
1.5 s, and 1.5 times longer after each timeout (a gentle back-off: a slow radio is not
flooded). The smoothing is robust, not TCP's moving average: the median of the last
:data:`SAMPLES` round trips (times :data:`MARGIN`) and their median absolute deviation,
because some answers come late by design (a vehicle that re-requests on its own timer
after our item or its request was lost: 0.5-1.5 s), and a moving average would learn
those outliers and stop resending early. Samples are timed from a message's last sending
(see :meth:`mavplan.link.transfers.Transfer._answered`). Until the first sample it is the
protocol's 1.5 s, so a 200 ms radio sees no early resend. However early the resends, a
step fails only after the protocol's whole window (:meth:`RetryPolicy.window_s`) without
an answer.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass, field
from typing import Protocol

#: the protocol's resend timeout and retries per step
TIMEOUT_S = 1.5
RETRIES = 5
#: the shortest resend timeout: below it a vehicle's own processing time could look like a loss
FLOOR_S = 0.1
#: each resend of one message waits this much longer than the one before: losses on a radio
#: are mostly independent, not congestion, so TCP's doubling would only add waiting
BACKOFF = 1.5
#: round trips the estimate is taken over, and the margin on their median
SAMPLES = 16
#: below this many samples the variation is taken as half the round trip
FEW_SAMPLES = 4
MARGIN = 1.25
#: the longest pause between one message and the next that must not overtake it, and the
#: pause before any round trip is known
SETTLE_MAX_S = 0.25
SETTLE_FIRST_S = 0.05
#: times one transfer is started again after a step ran out of retries (or the vehicle
#: abandoned it): a vehicle gives up on a transfer after its own retries, or reboots
RESTARTS = 3


class Clock(Protocol):
    """Seconds on a monotonic clock (tests give a fake one that a simulation advances)."""

    def __call__(self) -> float: ...


@dataclass
class RetryPolicy:
    """Resend timing shared by every transfer of a link (see the module docstring)."""

    timeout_s: float = TIMEOUT_S
    retries: int = RETRIES
    restarts: int = RESTARTS
    floor_s: float = FLOOR_S
    #: False: always ``timeout_s``, the protocol's fixed wait
    adaptive: bool = True
    clock: Clock = field(default=time.monotonic, repr=False)
    #: the round trips measured, newest last (at most :data:`SAMPLES`)
    rtts_s: list[float] = field(default_factory=list, repr=False)
    samples: int = 0

    @property
    def srtt_s(self) -> float | None:
        """The smoothed round trip: the median of the recent samples (None before the first)."""
        return statistics.median(self.rtts_s) if self.rtts_s else None

    @property
    def rttvar_s(self) -> float:
        """Its variation: the median absolute deviation of the recent samples; at least half
        the round trip while fewer than :data:`FEW_SAMPLES` are known (TCP's first RTTVAR:
        one sample says nothing of the spread)."""
        if not self.rtts_s:
            return 0.0
        mid = statistics.median(self.rtts_s)
        mad = statistics.median(abs(r - mid) for r in self.rtts_s)
        return max(mad, mid / 2) if len(self.rtts_s) < FEW_SAMPLES else mad

    def now(self) -> float:
        return self.clock()

    def rto_s(self, attempt: int = 0) -> float:
        """The wait before resend number ``attempt + 1`` of one message."""
        if not self.adaptive or self.srtt_s is None:
            return self.timeout_s
        base = max(self.floor_s, MARGIN * self.srtt_s + 4.0 * self.rttvar_s)
        return min(self.timeout_s, base * BACKOFF**attempt)

    def settle_s(self) -> float:
        """How long a message just sent may still be on its way behind the next one (a radio that
        reorders): a quarter of the round trip and four times its variation, at most
        :data:`SETTLE_MAX_S`, and :data:`SETTLE_FIRST_S` before any is known."""
        if self.srtt_s is None:
            return SETTLE_FIRST_S
        return min(SETTLE_MAX_S, 0.25 * self.srtt_s + 4.0 * self.rttvar_s)

    def window_s(self) -> float:
        """How long one step waits for an answer in all before it fails: the protocol's
        ``timeout_s`` for each of its ``retries + 1`` sendings, early resends or not (a vehicle
        whose own resends are that slow, like MAVSDK's server, still gets its turn)."""
        return self.timeout_s * (self.retries + 1)

    def sample(self, rtt_s: float) -> None:
        """A round trip measured on an answered message."""
        self.rtts_s.append(max(0.0, float(rtt_s)))
        del self.rtts_s[:-SAMPLES]
        self.samples += 1
