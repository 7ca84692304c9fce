"""`viz`: records the whole navstack to rerun on the ``sim_time`` timeline.

It subscribes to ``<ns>/**`` and draws the map (a GridMap at its origin and resolution), the
landmarks, the ground truth and the estimated pose with its 2-sigma covariance ellipse, the lidar
returns in the world frame, the planned path, the driven trail, and time series of v, w, the
localization error and the planning time (see `services.viz.scene` for every entity path).

    python -m services.viz --connect tcp/127.0.0.1:7447 --save run.rrd   # then: rerun run.rrd
    python -m services.viz --viewer rerun+http://127.0.0.1:9876/proxy    # a running viewer
    python -m services.viz --serve                                       # the web viewer
    python -m services.viz --serve --serve-address 0.0.0.0               # ... on every interface

The pieces: `core` (the maths, pure numpy), `scene` (messages -> rerun entities), `node` (Zenoh
-> bounded queue -> one logging thread), `config` (the ``[viz]`` table).
"""

from __future__ import annotations

import argparse
from typing import Any

from common.runtime import ServiceSpec
from services.viz.config import VizConfig
from services.viz.node import VizNode


def add_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("rerun sinks (any combination; none: save to navstack.rrd)")
    g.add_argument("--save", metavar="FILE.rrd", default=None,
                   help="write the recording to this file (open it with `rerun FILE.rrd`)")
    # `--connect` already names the Zenoh endpoint (every navstack process has it), so the
    # viewer's URL gets its own flag.
    g.add_argument("--viewer", "--rerun-connect", dest="viewer", metavar="URL", nargs="?",
                   const="rerun+http://127.0.0.1:9876/proxy", default=None,
                   help="stream to a running rerun viewer (default URL: %(const)s)")
    g.add_argument("--serve", action="store_true", default=None,
                   help="host a gRPC server and the rerun web viewer (ports from [viz]), on "
                        "loopback unless --serve-address says otherwise")
    g.add_argument("--serve-address", metavar="IP", default=None,
                   help="with --serve: the address to bind to (default 127.0.0.1; 0.0.0.0 is "
                        "every interface, with no authentication)")


def overrides(args: argparse.Namespace) -> dict[str, Any]:
    return {"save_path": args.save, "viewer_url": args.viewer, "serve": args.serve,
            "serve_address": args.serve_address}


SPEC = ServiceSpec("viz", VizConfig, VizNode, add_arguments=add_arguments, overrides=overrides,
                   description="Record the navstack to rerun (.rrd file, viewer or web viewer).")
