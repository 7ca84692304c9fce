"""The simulation service: a pymunk world, a TurtleBot3 Burger (base controller, wheel motors),
its sensors, and the clock.

Run it as ``python -m services.sim [--world NAME | --map FILE.yaml] [--spawn X,Y,THETA]
[--rtf F] [--seed N] [--drive motor|kinematic]`` (docs/sim.md). The pure parts (`core`,
`drive`, `motors`, `tuning`, `sensors`, `worlds`, `shapes`) import no middleware; `node` wires
them to Zenoh and holds the `SPEC`.
"""
