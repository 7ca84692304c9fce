"""The planner service: A* and Dijkstra on the robot's configuration space (issue 5).

`search.py` holds the compiled search kernels (one A* for both algorithms, the distance
transform, components, line of sight), `core.py` the `Planner` (map -> configuration space ->
path, typed failures), `node.py` wires it to `<ns>/map`, `<ns>/pose`, `<ns>/goal`,
`<ns>/goal/cancel`, `<ns>/nav/status` and publishes `<ns>/path` and `<ns>/nav/status`.
`movingai.py` reads the Moving AI benchmark files for the tests and the bench.
See docs/planner.md.
"""
