# The locked bus on Docker Compose (docs/deploy.md, docs/reliability.md): an override file that
# puts the router on TLS with mutual certificates and the access-control list by role, and gives
# every container the Zenoh config of its role. Make the certificates once, then start:
#
#   ./navstack secure ./secure --mount /secure        # CA, certificates, configs (reused later)
#   docker compose -f docker-compose.yml -f docker-compose.secure.yml up --build
#   docker compose -f docker-compose.yml -f docker-compose.secure.yml run --rm cli \
#       navstack goal 1.5 -0.5 --wait                  # the cli has the user role
#
# `navstack secure` writes the configs for the router at tls/[::]:7447, services connecting to
# tls/router:7447 (the router's certificate names `router`), namespace tb3, the certificates
# seen at /secure; each service runs the launcher's command with --connect tls/router:7447 and
# --zenoh-config /secure/<its name>.json5 (tests/unit/test_compose.py checks it).
services:
  router:
    command: ["-c", "/secure/router.json5"]
    volumes: ["./secure:/secure:ro"]

  sim:
    volumes: ["./secure:/secure:ro"]
    command: ["python", "-m", "services.sim", "--connect", "tls/router:7447", "--ns", "tb3",
              "--config", "/app/launch/profiles/default.toml",
              "--zenoh-config", "/secure/sim.json5"]

  localization:
    volumes: ["./secure:/secure:ro"]
    command: ["python", "-m", "services.localization", "--connect", "tls/router:7447",
              "--ns", "tb3", "--config", "/app/launch/profiles/default.toml",
              "--zenoh-config", "/secure/localization.json5",
              "--initial-pose=-2.000000,-0.500000,0.000000"]

  planner:
    volumes: ["./secure:/secure:ro"]
    command: ["python", "-m", "services.planner", "--connect", "tls/router:7447", "--ns", "tb3",
              "--config", "/app/launch/profiles/default.toml",
              "--zenoh-config", "/secure/planner.json5"]

  controller:
    volumes: ["./secure:/secure:ro"]
    command: ["python", "-m", "services.controller", "--connect", "tls/router:7447",
              "--ns", "tb3", "--config", "/app/launch/profiles/default.toml",
              "--zenoh-config", "/secure/controller.json5"]

  navigator:
    volumes: ["./secure:/secure:ro"]
    command: ["python", "-m", "services.navigator", "--connect", "tls/router:7447",
              "--ns", "tb3", "--config", "/app/launch/profiles/default.toml",
              "--zenoh-config", "/secure/navigator.json5"]

  viz:
    volumes: ["./recordings:/data", "./secure:/secure:ro"]
    command: ["python", "-m", "services.viz", "--connect", "tls/router:7447", "--ns", "tb3",
              "--config", "/app/launch/profiles/default.toml",
              "--zenoh-config", "/secure/viz.json5", "--save", "navstack.rrd"]

  ros2:
    volumes: ["./secure:/secure:ro"]
    command: ["python", "-m", "services.ros2", "--connect", "tls/router:7447", "--ns", "tb3",
              "--config", "/app/launch/profiles/default.toml",
              "--zenoh-config", "/secure/ros2.json5"]

  cli:
    volumes: ["./secure:/secure:ro"]
    environment:
      ZENOH_CONFIG: /secure/user.json5
