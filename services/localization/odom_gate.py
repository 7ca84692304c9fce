"""The odometry plausibility gate: drop odometry the TurtleBot3 cannot have produced.

Localization integrates the measured twist (v, w) of every `<ns>/odom` message over the time
since the previous one, so one foreign publisher (a second sim, a replayed bag, a test's rogue)
moves the estimate at will unless its messages are told apart. The gate compares each message
with the last one it let through, its *reference* r, over ``dt = t - t_r``:

    |v| <= k v_max,   |w| <= k w_max                                    (the twist)
    |(x, y) - (x_r, y_r)| <= k v_max dt + slack_m                         (the implied speed)
    |wrap(theta - theta_r)| <= k w_max dt + slack_rad                    (the implied turn rate)

with v_max, w_max the robot's limits (``[robot]`` max_speed_mps, max_turn_rate_radps; 0.22 m/s,
2.84 rad/s) and k = ``odom_speed_margin`` (2 by default: wheel slip, encoder noise and the PID's
overshoot stay far inside it). The pose is the odometry frame's own integration, so successive
messages of one source move by at most what the robot can drive in between; a second source's
poses are elsewhere, and its messages fail the test. This is robot_localization's rejection
idea (``odom0_pose_rejection_threshold`` / ``odom0_twist_rejection_threshold``: a measurement
too far from what the filter expects is not fused) with the bound written in the robot's
physical limits rather than as a Mahalanobis distance: here the odometry is the filter's
control input, not a measurement with a covariance.

Stamps: a message not after the reference is passed on untouched (the `Localizer` skips
duplicates and out-of-order stamps and counts them). A stamp more than ``restart_backjump_s``
back is a restarted sim, or a publisher whose clock lags: it is dropped like a jump, and taken
for a restart (the new reference, and the filter re-anchors its time) only once a chain, below,
shows a source moving like a robot from it.

Re-anchoring: if the reference itself was foreign (the first message came from a rogue) or the
odometry frame was reset without a stamp jump, every genuine message would fail. So rejected
messages are kept as the heads of a few *chains*: a rejected message that passes the test
against a chain's head extends that chain; ``odom_reanchor_count`` messages in a row that are
plausible one after another (a source that moves like a robot) become the reference. Random
garbage never forms a chain; a well-formed second robot would, and is the locked bus's business
(docs/reliability.md, threat model).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from common.geometry import wrap_angle
from common.messages import Odometry

MAX_CHAINS = 16
"""Candidate chains kept at once (the least recently extended is forgotten first): more than
the messages a 5x rogue puts between two genuine ones, so the genuine chain survives them."""


CHAIN_MAX_GAP_S = 0.5
"""A chain links messages at most this far apart (sim time): an old head would otherwise allow
metres of motion, and random garbage would land within that often."""


OdomSample = Odometry
"""What the gate judges: the Odometry message itself (stamp, x, y, theta, v, w)."""


@dataclass(frozen=True)
class GateLimits:
    max_speed_mps: float
    """k v_max: the fastest the odometry may say or imply the robot moved."""
    max_turn_radps: float
    """k w_max."""
    slack_m: float
    slack_rad: float
    reanchor_count: int
    restart_backjump_s: float


class GateVerdict(Enum):
    PASS = "pass"
    """Plausible against the reference: it is the reference now."""
    STAMP = "stamp"
    """Not after the reference (duplicate or out of order): the filter decides."""
    RESTART = "restart"
    """Stamp far back, the last of a plausible chain: the sim restarted; the new reference."""
    REANCHORED = "reanchored"
    """The last of a plausible chain of rejected messages: the new reference."""
    TWIST = "twist"
    """Dropped: |v| or |w| beyond the limits."""
    JUMP = "jump"
    """Dropped: its pose is further from the reference than the robot can move in dt."""

    @property
    def dropped(self) -> bool:
        return self in (GateVerdict.TWIST, GateVerdict.JUMP)


class OdometryGate:
    """See the module docstring. One thread; time enters with the samples' stamps."""

    def __init__(self, limits: GateLimits) -> None:
        self.limits = limits
        self.reference: OdomSample | None = None
        self._chains: list[tuple[OdomSample, int]] = []
        self.dropped = {GateVerdict.TWIST: 0, GateVerdict.JUMP: 0}
        self.reanchored = 0

    def why_implausible(self, ref: OdomSample, s: OdomSample) -> str | None:
        """Why `s` cannot follow `ref` from one TurtleBot3 (None: it can); s after ref."""
        lim = self.limits
        dt = s.stamp - ref.stamp
        moved_m = math.hypot(s.x - ref.x, s.y - ref.y)
        turned = abs(wrap_angle(s.theta - ref.theta))
        if moved_m > lim.max_speed_mps * dt + lim.slack_m:
            return (f"pose jumped {moved_m:.3g} m in {dt:.3g} s (at most "
                    f"{lim.max_speed_mps * dt + lim.slack_m:.3g} m)")
        if turned > lim.max_turn_radps * dt + lim.slack_rad:
            return (f"heading jumped {turned:.3g} rad in {dt:.3g} s (at most "
                    f"{lim.max_turn_radps * dt + lim.slack_rad:.3g} rad)")
        return None

    def check(self, s: OdomSample) -> tuple[GateVerdict, str]:
        """The verdict on `s`, and for a drop the reason (for the log line)."""
        lim = self.limits
        if abs(s.v) > lim.max_speed_mps or abs(s.w) > lim.max_turn_radps:
            self.dropped[GateVerdict.TWIST] += 1
            return GateVerdict.TWIST, (f"implausible twist v={s.v:.3g} m/s, w={s.w:.3g} rad/s "
                                       f"(at most {lim.max_speed_mps:.3g} m/s, "
                                       f"{lim.max_turn_radps:.3g} rad/s)")
        ref = self.reference
        if ref is None:
            self.reference = s
            return GateVerdict.PASS, ""
        if s.stamp < ref.stamp - lim.restart_backjump_s:
            # A restarted sim, or a publisher whose clock lags: only a plausible chain of
            # such messages is taken for a restart (the filter then re-anchors its time).
            if self._extend_chain(s):
                self._restart(s)
                return GateVerdict.RESTART, ""
            self.dropped[GateVerdict.JUMP] += 1
            return GateVerdict.JUMP, (f"stamp {s.stamp:.3f} s is {ref.stamp - s.stamp:.3g} s "
                                      "behind the odometry (a restart is taken after "
                                      f"{lim.reanchor_count} plausible messages in a row)")
        if s.stamp <= ref.stamp:
            return GateVerdict.STAMP, ""
        why = self.why_implausible(ref, s)
        if why is None:
            self.reference = s
            return GateVerdict.PASS, ""
        if self._extend_chain(s):
            self._restart(s)
            self.reanchored += 1
            return GateVerdict.REANCHORED, ""
        self.dropped[GateVerdict.JUMP] += 1
        return GateVerdict.JUMP, why

    def _restart(self, s: OdomSample) -> None:
        self.reference = s
        self._chains.clear()

    def _extend_chain(self, s: OdomSample) -> bool:
        """Put rejected `s` on the chain it continues (or a new one); True when that chain is
        long enough to become the reference."""
        for i, (head, n) in enumerate(self._chains):
            if (0.0 < s.stamp - head.stamp <= CHAIN_MAX_GAP_S
                    and self.why_implausible(head, s) is None):
                del self._chains[i]
                if n + 1 >= self.limits.reanchor_count:
                    return True
                self._chains.append((s, n + 1))
                return False
        self._chains.append((s, 1))
        if len(self._chains) > MAX_CHAINS:
            del self._chains[0]
        return self.limits.reanchor_count <= 1
