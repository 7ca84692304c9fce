"""`ticker`: publishes a Pose2D on `<ns>/test/ticker` every `period_s` of wall time, and echoes
every Pose2D it gets on `<ns>/test/echo_in` to `<ns>/test/echo_out`, and publishes a Clock on
`<ns>/test/sim_tick` every `sim_period_s` of sim time (driven by `<ns>/clock`). It exercises the
runtime: a run loop, a sim-clock timer, a subscription that drops bad input, a publisher, the
liveliness token."""

from __future__ import annotations

from dataclasses import dataclass

from common import messages as m
from common.config import require_positive
from common.runtime import Service, ServiceSpec, main_for


@dataclass(frozen=True)
class TickerConfig:
    period_s: float = 0.05
    sim_period_s: float = 0.5

    def __post_init__(self) -> None:
        require_positive(self, "ticker", "period_s", "sim_period_s")


class TickerNode:
    def __init__(self, svc: Service[TickerConfig]) -> None:
        self.svc = svc
        self.out = svc.publisher(f"{svc.ns}/test/ticker")
        self.echo = svc.publisher(f"{svc.ns}/test/echo_out")
        svc.subscribe(f"{svc.ns}/test/echo_in", m.Pose2D, self.echo.put)
        self.count = 0
        self.sim_tick = svc.publisher(f"{svc.ns}/test/sim_tick")
        svc.every(svc.config.sim_period_s, lambda stamp: self.sim_tick.put(m.Clock(stamp=stamp)))

    def run(self) -> None:
        while not self.svc.stopping.wait(self.svc.config.period_s):
            self.count += 1
            self.out.put(m.Pose2D(stamp=float(self.count), x=float(self.count), y=0.0, theta=0.0))


SPEC = ServiceSpec("ticker", TickerConfig, TickerNode, description=__doc__)

if __name__ == "__main__":
    main_for(SPEC)
