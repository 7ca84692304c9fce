"""`relay`: republishes every Pose2D from `<ns>/test/ticker` on `<ns>/test/relay` with y set to
its own pid (so a test can tell a restarted relay from the first one). Garbage on its input is
dropped by the runtime."""

from __future__ import annotations

import os
from dataclasses import dataclass

from common import messages as m
from common.runtime import Service, ServiceSpec, main_for


@dataclass(frozen=True)
class RelayConfig:
    pass


class RelayNode:
    def __init__(self, svc: Service[RelayConfig]) -> None:
        self.out = svc.publisher(f"{svc.ns}/test/relay")
        svc.subscribe(f"{svc.ns}/test/ticker", m.Pose2D, self.on_tick)

    def on_tick(self, msg: m.Pose2D) -> None:
        self.out.put(m.Pose2D(stamp=msg.stamp, x=msg.x, y=float(os.getpid()), theta=0.0))


SPEC = ServiceSpec("relay", RelayConfig, RelayNode, description=__doc__)

if __name__ == "__main__":
    main_for(SPEC)
