"""The planner server: paths on the robot's configuration space, on request (issues 5, 12).

`registry.py` holds the algorithms by name (`astar.py` registers "astar" and "dijkstra", both
on the compiled search of `search.py`; any module of this package that calls
`registry.register` adds one), `core.py` the `Planner` (costmap layers -> configuration space ->
snapping -> registered search -> shortcut path, typed failures), `node.py` the server: the
`<ns>/planner/plan` and `<ns>/planner/clear` queryables and `<ns>/costmap`. `movingai.py` reads
the Moving AI benchmark files for the tests and the bench. See docs/planner.md.
"""
