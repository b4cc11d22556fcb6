# A Zenoh router (zenohd) beside the robot's services, with mutual TLS and the ACL of
# `minibus security init`: every service presents its own certificate and may publish
# only its own keys. Make the security directory first (see docker/README.md):
#   minibus security init security --host zenoh --host localhost --host 127.0.0.1 --router-root /zenoh/security
#   docker compose -f docker/compose.yaml up --build
services:
  zenoh:
    image: eclipse/zenoh:1.10.2
    command: ["-c", "/zenoh/security/router.json5"]
    volumes:
      - ../security:/zenoh/security:ro   # router.json5, ca.pem, certs/router*.pem
    ports:
      # mutual TLS: only holders of a certificate of the robot's CA get in; other
      # machines of the robot (and `minibus ... --security`) connect here
      - "7447:7447"
    restart: unless-stopped

  minibus:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: minibus
    # the robot of config/robot.yaml, its services joining the router as Zenoh clients,
    # each with its own certificate of ../security
    command: ["up", "--connect", "tls/zenoh:7447", "--security", "/app/security", "--state", "/app/state"]
    volumes:
      - ../security:/app/security:ro
      - minibus-state:/app/state   # what the robot learns survives the container
    depends_on:
      - zenoh
    restart: unless-stopped
    stop_grace_period: 10s

volumes:
  minibus-state:
