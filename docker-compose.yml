# navstack on Docker Compose: the official Zenoh router plus one container per process of the
# default stack profile (launch/profiles/default.toml), all built from the one Dockerfile.
#
#   docker compose up --build                      # router, sim, localization, planner, controller, viz, ros2
#   docker compose run --rm cli navstack goal 1.5 -0.5  # a goal (status, echo KEY, cancel too)
#   rerun recordings/navstack.rrd                  # open what viz recorded
#
# Each service runs the same command the launcher (`navstack up`) runs:
#   python -m <module> --connect tcp/router:7447 --ns tb3 --config /app/launch/profiles/default.toml <args>
# (localization also gets the launcher's --initial-pose: the spawn of the profile's world)
# so the profile's tables ([sim], [planner], ...) configure the containers exactly as they do a
# local stack. docs/deploy.md explains how to run one service on another host instead.
name: navstack

x-navstack: &navstack
  build: .
  image: navstack:0.1.0
  init: true                     # SIGTERM reaches python: services stop cleanly within 2 s
  restart: unless-stopped        # as the launcher's supervisor does
  depends_on: [router]
  environment:
    RERUN_TELEMETRY_ENABLED: "false"

services:
  router:
    # The zenohd image of the same version as the eclipse-zenoh Python package (1.10.2).
    image: eclipse/zenoh:1.10.2
    command: ["--listen", "tcp/[::]:7447", "--no-multicast-scouting"]
    ports: ["7447:7447"]         # services on other hosts connect to tcp/<this host>:7447
    restart: unless-stopped

  sim:
    <<: *navstack
    command: ["python", "-m", "services.sim", "--connect", "tcp/router:7447", "--ns", "tb3",
              "--config", "/app/launch/profiles/default.toml"]

  localization:
    <<: *navstack
    # As the launcher does: start the EKF where the sim spawns the robot (the world's spawn).
    command: ["python", "-m", "services.localization", "--connect", "tcp/router:7447",
              "--ns", "tb3", "--config", "/app/launch/profiles/default.toml",
              "--initial-pose=-2.000000,-0.500000,0.000000"]

  planner:
    <<: *navstack
    command: ["python", "-m", "services.planner", "--connect", "tcp/router:7447", "--ns", "tb3",
              "--config", "/app/launch/profiles/default.toml"]

  controller:
    <<: *navstack
    command: ["python", "-m", "services.controller", "--connect", "tcp/router:7447",
              "--ns", "tb3", "--config", "/app/launch/profiles/default.toml"]

  viz:
    <<: *navstack
    # `--save navstack.rrd` is relative: it lands in /data, which is ./recordings on the host.
    working_dir: /data
    volumes: ["./recordings:/data"]
    command: ["python", "-m", "services.viz", "--connect", "tcp/router:7447", "--ns", "tb3",
              "--config", "/app/launch/profiles/default.toml", "--save", "navstack.rrd"]

  ros2:
    <<: *navstack
    # The ROS 2 view: ROS 2 tools with RMW_IMPLEMENTATION=rmw_zenoh_cpp connecting to this
    # router (port 7447 on the host) see /scan, /map, /tf, ... (docs/ros2.md).
    command: ["python", "-m", "services.ros2", "--connect", "tcp/router:7447", "--ns", "tb3",
              "--config", "/app/launch/profiles/default.toml"]

  cli:
    # `docker compose run --rm cli navstack goal 1.5 -0.5`: the navstack command, pointed at
    # the router through a Zenoh config file (ZENOH_CONFIG), so no --connect is needed.
    <<: *navstack
    restart: "no"
    profiles: ["cli"]            # not started by `docker compose up`, only by `run`
    environment:
      RERUN_TELEMETRY_ENABLED: "false"
      NAVSTACK_NS: tb3
      ZENOH_CONFIG: /etc/navstack/zenoh-client.json5
    configs:
      - source: zenoh-client
        target: /etc/navstack/zenoh-client.json5
    command: ["navstack", "status"]

configs:
  zenoh-client:
    # Strict JSON (valid JSON5): a client of the router, multicast scouting off.
    content: |
      {"mode": "client",
       "connect": {"endpoints": ["tcp/router:7447"]},
       "scouting": {"multicast": {"enabled": false}}}
