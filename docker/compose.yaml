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
    # the robot of config/robot.yaml, its services joining the router as Zenoh clients
    command: ["up", "--connect", "tcp/zenoh:7447", "--state", "/app/state"]
    volumes:
      - minibus-state:/app/state   # what the robot learns survives the container
    depends_on:
      - zenoh
    restart: unless-stopped
    stop_grace_period: 10s

volumes:
  minibus-state:
