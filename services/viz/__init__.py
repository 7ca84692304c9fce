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
-> bounded queue -> one logging thread, and the `SPEC`), `config` (the ``[viz]`` table).
"""
