# A Zenoh router (zenohd) beside the robot's services, which join it in client mode.
#   docker compose -f docker/compose.yaml up --build
# See docker/README.md.
services:
  zenoh:
    image: eclipse/zenoh:1.10.2
    command: ["-c", "/zenoh/router.json5"]
    volumes:
      - ../config/zenoh/router.json5:/zenoh/router.json5:ro
    ports:
      - "7447:7447"   # other machines of the robot connect here
    restart: unless-stopped

  minibus:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: minibus
    # compose-bus.yaml: the demo robot with `bus: {mode: client, connect: [tcp/zenoh:7447]}`
    command: ["up", "--config", "config/zenoh/compose-bus.yaml"]
    volumes:
      - ../config/zenoh/compose-bus.yaml:/app/config/zenoh/compose-bus.yaml:ro
    depends_on:
      - zenoh
    restart: unless-stopped
    stop_grace_period: 10s
