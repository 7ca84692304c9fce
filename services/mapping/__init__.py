"""The mapping service: an occupancy grid built from `<ns>/scan` at the pose of `<ns>/pose`
(issue 8).

`core.py` holds the growing log-odds grid (`LogOddsMap`) and the correlative scan-to-map
matcher (`match`), `explore.py` the frontier logic of ``navstack explore`` (on the planner's own
configuration space), `node.py` wires the core to `<ns>/scan`, `<ns>/pose`, `<ns>/clock` and
publishes (and answers `get` on) `<ns>/map`. Run it as ``python -m services.mapping``;
see docs/mapping.md.
"""
