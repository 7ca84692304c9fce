"""Step responses of the wheel PIDs on the whole motor model (PID, motors, tyres, body), for the
tuning test and bench/bench_sim.py. Pure: a `SimCore` in an open room, stepped by hand.

A step is a twist held from rest: a step in v makes both wheels step to v / r, a step in w makes
them step to -+w b / (2 r). The twist profile's acceleration limits are lifted for the test
(they are the firmware's comfort ramp, not the loop), so each wheel's set-point is a true step
and the figures are the PID loop's own. They are taken on the wheels' true speed (the loop's
output); the encoder speed the PID sees is that plus quantisation (one tick over the 20 ms window
is 0.077 rad/s, 1.3 % of 6 rad/s); with the ramp on, the set-point reaches 0.22 m/s in
0.09 s and 2.84 rad/s in 0.9 s, and the wheels track the ramp.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from services.sim.config import SimConfig
from services.sim.core import SimCore
from services.sim.motors import StepMetrics, step_metrics
from services.sim.worlds import parse_world

OPEN_ROOM = {"spawn": [0.0, 0.0, 0.0],
             "walls": [{"points": [[-5.0, -5.0], [5.0, -5.0], [5.0, 5.0], [-5.0, 5.0]],
                        "thickness_m": 0.1, "closed": True}]}


@dataclass(frozen=True)
class StepResponse:
    times_s: list[float]
    setpoints: tuple[float, float]
    measured: tuple[list[float], list[float]]
    """Encoder speeds (rad/s) of (left, right), one per physics step: what the PID sees."""
    true: tuple[list[float], list[float]]
    """The wheels' true speeds (rad/s): the loop's output, which the figures are of."""
    efforts: tuple[list[float], list[float]]
    metrics: tuple[StepMetrics, StepMetrics]


def step_response(v_mps: float, w_radps: float, cfg: SimConfig | None = None,
                  duration_s: float = 1.0, t0_s: float = 0.05) -> StepResponse:
    """Hold (v, w) from `t0_s` for `duration_s` (commands at 20 Hz); figures per wheel."""
    cfg = cfg if cfg is not None else SimConfig()
    cfg = replace(cfg, drive="motor", robot=replace(
        cfg.robot, max_linear_accel_mps2=1e6, max_angular_accel_radps2=1e6))
    core = SimCore(parse_world(OPEN_ROOM, "open-room", Path(".")), cfg)
    assert core.wheels is not None
    every = cfg.steps_per(20.0)
    times: list[float] = []
    measured: tuple[list[float], list[float]] = ([], [])
    efforts: tuple[list[float], list[float]] = ([], [])
    true: tuple[list[float], list[float]] = ([], [])
    for _ in range(int(round((t0_s + duration_s) * cfg.physics_rate_hz))):
        if core.time_s >= t0_s - 1e-12 and core.steps % every == 0:
            core.command(v_mps, w_radps)
        core.step()
        times.append(core.time_s)
        for i, reading in enumerate(core.wheel_readings()):
            measured[i].append(reading.measured_radps)
            efforts[i].append(reading.effort)
            true[i].append(core.wheels.omega_radps[i])
    sp = core.wheels.setpoint_radps
    metrics = (step_metrics(times, true[0], sp[0], t0_s),
               step_metrics(times, true[1], sp[1], t0_s))
    return StepResponse(times, sp, measured, true, efforts, metrics)
