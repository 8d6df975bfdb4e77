# excaview with docker-compose (docs/DEPLOY.md): the render daemon, a simulated machine that
# feeds it over the network as a real excavator would, and the load harness on demand.
#
#   docker-compose build                    # or scripts/docker-check, which also proves the image
#   docker-compose up -d daemon machine     # operators: excaview-view --server HOST:50051
#   docker-compose run --rm bench           # 20 s of load -> out/bench/bench.json
#   docker-compose down                     # the recording stays in the volume sim-cache
#
# Variables (a .env file beside this one, or the shell): EXCAVIEW_PORT (50051), EXCAVIEW_RIG
# (the 2048 px simulated rig; /opt/excaview/assets/sim_rig/rig_512.yaml renders its recording
# in seconds instead of minutes), EXCAVIEW_BENCH_DURATION (20), EXCAVIEW_BENCH_VIEWERS (1),
# EXCAVIEW_IMAGE (excaview:latest).
#
# Host networking, for every service: the daemon listens on the host's own port and the
# machine and the harness reach it at 127.0.0.1. It works on engines started without a bridge
# (`dockerd --bridge=none --iptables=false`, as scripts/docker-check does where the kernel
# offers no netfilter), where compose's own network cannot be made, and it keeps NAT out of
# the frame path. The daemon then serves every interface of the host (0.0.0.0): firewall the
# port, or set the listen address to one interface (command: below). A machine on another
# host points `excaview-sim replay --server` or its own client at HOST:EXCAVIEW_PORT.

x-excaview: &excaview
  image: ${EXCAVIEW_IMAGE:-excaview:latest}
  network_mode: host
  # The daemons stop on SIGTERM within 2 s (docs/SERVER.md).
  stop_grace_period: 5s

services:
  daemon:
    <<: *excaview
    build:
      context: .
      network: host   # apt in the build stages
    # The image's CMD: excaview-server --rig $EXCAVIEW_RIG --listen 0.0.0.0:$EXCAVIEW_PORT;
    # its HEALTHCHECK asks grpc.health.v1 on 127.0.0.1:$EXCAVIEW_PORT.
    environment:
      EXCAVIEW_PORT: ${EXCAVIEW_PORT:-50051}
      EXCAVIEW_RIG: ${EXCAVIEW_RIG:-/opt/excaview/assets/sim_rig/rig.yaml}
    restart: unless-stopped

  machine:
    <<: *excaview
    # The simulated excavator: replays the digging cycle at 15 Hz in a loop and retries a
    # daemon that is not up yet, so plain start order is enough. Its recording must be of the
    # daemon's rig; it is rendered on first start into the volume (about 4 minutes at 2048 px).
    command: ["excaview-sim", "replay", "--server", "127.0.0.1:${EXCAVIEW_PORT:-50051}",
              "--rig", "${EXCAVIEW_RIG:-/opt/excaview/assets/sim_rig/rig.yaml}"]
    depends_on: [daemon]
    volumes:
      - sim-cache:/var/cache/excaview
    # The image's HEALTHCHECK is the daemon's; on the host network it would report the
    # daemon's health under this service's name.
    healthcheck:
      disable: true
    restart: unless-stopped

  bench:
    <<: *excaview
    profiles: [bench]   # only with `docker-compose run bench` or --profile bench
    command: ["excaview-bench", "--server", "127.0.0.1:${EXCAVIEW_PORT:-50051}",
              "--duration", "${EXCAVIEW_BENCH_DURATION:-20}", "--viewers", "${EXCAVIEW_BENCH_VIEWERS:-1}",
              "--json", "/out/bench.json"]
    depends_on: [daemon]
    # Root so that it can write into the host folder ./out/bench, which docker creates as root.
    user: "0:0"
    volumes:
      - ./out/bench:/out
    healthcheck:
      disable: true

volumes:
  sim-cache:
