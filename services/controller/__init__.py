"""The controller server: follows the navigator's path, runs its recovery behaviors (issue 12).

`registry.py` holds the path-following algorithms by name (`rpp.py` registers "rpp", regulated
pure pursuit after Nav2's RPP), `core.py` the `PathFollower` that wraps the registered
algorithm in the checks every controller needs (stale pose, progress, goal and final heading,
collision stop, acceleration limits), `behaviors.py` spin / backup / wait, `node.py` the server
on `<ns>/path`, `<ns>/controller/behavior`, `<ns>/pose`, `<ns>/scan` and `<ns>/clock`,
publishing `<ns>/cmd_vel` and `<ns>/controller/state`. See docs/controller.md.
"""
