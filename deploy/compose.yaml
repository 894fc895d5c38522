# A multi-host setup in containers: one router and one container per node, as on separate hosts.
# Certificates in deploy/tls/ (see deploy/README.md). Run from deploy/: `docker compose up`.
name: empc

x-node: &node
  build: { context: .., dockerfile: deploy/Dockerfile }
  image: empc:latest
  depends_on: [router]
  networks: [bus]
  volumes:
    - ./zenoh:/etc/empc/zenoh:ro
    - ./tls:/etc/empc/tls:ro

services:
  router:
    image: eclipse/zenoh:1.10.2
    command: ["--config", "/etc/empc/zenoh/router.json5"]
    networks:
      bus:
        aliases: [router.empc.local]
    volumes:
      - ./zenoh:/etc/empc/zenoh:ro
      - ./tls:/etc/empc/tls:ro

  emulator-d1:
    <<: *node
    command: ["serve", "emulator", "pmsm", "--drive", "d1", "--mode", "realtime",
              "--zenoh-config", "/etc/empc/zenoh/client-emulator-d1.json5"]

  runtime-d1:
    <<: *node
    command: ["serve", "runtime", "--drive", "d1", "--controller", "pmsm-empsc",
              "--zenoh-config", "/etc/empc/zenoh/client-runtime-d1.json5"]

  logger:
    <<: *node
    command: ["serve", "logger", "--out", "/var/lib/empc/sessions/session.mcap", "--rotate-mb", "512",
              "--zenoh-config", "/etc/empc/zenoh/client-logger.json5"]
    stop_grace_period: 30s
    volumes:
      - ./zenoh:/etc/empc/zenoh:ro
      - ./tls:/etc/empc/tls:ro
      - sessions:/var/lib/empc/sessions

networks:
  bus: {}

volumes:
  sessions: {}
