"""The controller service: a regulated pure-pursuit path follower (after Nav2's RPP).

`core.py` holds the algorithm (pure, numpy only), `node.py` wires it to `<ns>/path`,
`<ns>/pose`, `<ns>/scan`, `<ns>/goal`, `<ns>/goal/cancel` and `<ns>/clock`, and publishes
`<ns>/cmd_vel` and `<ns>/nav/status`. See docs/controller.md.
"""
