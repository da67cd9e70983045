# unrealnet with a Zenoh router and a simulated robot.
#
#   docker compose -f deploy/docker-compose.yml up --build
#
# after making the secrets (bash deploy/secrets/make-dev-secrets.sh: a token
# per role and a self-signed certificate for localhost), then open
# https://localhost:8080/?access_token=<token> (web view), gRPC over TLS on
# localhost:50051 (`authorization: Bearer <token>`), and
# Zenoh clients (deploy/zenoh/client.json5 with tcp/localhost:7447) through
# the router. Paths are relative to this file (deploy/); the build context
# is the repository root. The project name defaults to this folder's
# (`deploy`); pass `-p unrealnet` for another. (No top-level `name:` so the
# file also loads in docker-compose 1.29.)

services:
  zenohd:
    image: eclipse/zenoh:1.10.2
    # The image's entrypoint runs `zenohd "$@"`.
    command: ["-c", "/etc/zenoh/router.json5"]
    init: true
    restart: unless-stopped
    volumes:
      - ./zenoh/router.json5:/etc/zenoh/router.json5:ro
    environment:
      RUST_LOG: info
    ports:
      - "7447:7447"

  unrealnet:
    image: unrealnet:local
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    # The image's CMD: serve --config /etc/unrealnet/unrealnet.toml
    command: ["serve", "--config", "/etc/unrealnet/unrealnet.toml"]
    restart: unless-stopped
    # `serve` shuts down gracefully on SIGINT (see the Dockerfile).
    stop_signal: SIGINT
    depends_on:
      zenohd:
        condition: service_started
    volumes:
      - ./unrealnet.toml:/etc/unrealnet/unrealnet.toml:ro
      # tokens.toml, tls.crt, tls.key: auth and TLS are on in unrealnet.toml.
      # Make them first (bash deploy/secrets/make-dev-secrets.sh, or your
      # own; deploy/README.md, "Secrets"); git ignores them.
      - ./secrets:/run/secrets/unrealnet:ro
      # state.dir: the fused-map checkpoints, kept across restarts and
      # re-creations of the container (the image's /var/lib/unrealnet is
      # owned by its user 10001).
      - unrealnet-state:/var/lib/unrealnet
    environment:
      # A Zenoh client of the router instead of the file's listening peer.
      # A client that cannot reach the router at start exits; `restart`
      # brings it back once zenohd is up.
      UNREALNET_ZENOH_MODE: client
      UNREALNET_ZENOH_CONNECT: tcp/zenohd:7447
      UNREALNET_ZENOH_LISTEN: ""
      # no listener here: the router is the door (unrealnet.toml's
      # standalone login listener is not used)
      UNREALNET_ZENOH_CONFIG_FILE: ""
      UNREALNET_ZENOH_ROBOTS: "*"
    ports:
      - "8080:8080"
      - "50051:50051"
    healthcheck:
      # The image's HEALTHCHECK: GET /healthz on the health listener (:8081,
      # plain HTTP, its own connection limits) over bash's /dev/tcp.
      test:
        - CMD
        - bash
        - -c
        - "exec 3<>/dev/tcp/127.0.0.1/8081 && printf 'GET /healthz HTTP/1.0\\r\\nHost: localhost\\r\\n\\r\\n' >&3 && head -n 1 <&3 | grep -q ' 200 '"
      interval: 15s
      timeout: 3s
      start_period: 20s
      retries: 3
    cpus: 2.0
    mem_limit: 1g

  robot:
    # The image the unrealnet service builds (Compose does not pull an image
    # that another service of the project builds).
    image: unrealnet:local
    # A simulated robot publishing clouds and poses through the router
    # (`unrealnet demo --robot-only ENDPOINT`: the robot only, no server and
    # no planner of its own; see src/cli/demo.rs).
    command: ["demo", "--robot-only", "tcp/zenohd:7447", "--robot", "demo-robot"]
    restart: on-failure
    stop_signal: SIGINT
    depends_on:
      unrealnet:
        condition: service_healthy
    # Not a server: the image's HEALTHCHECK (GET :8080/healthz) does not apply.
    healthcheck:
      disable: true

volumes:
  # Fused-map checkpoints (state.dir in unrealnet.toml).
  unrealnet-state:
