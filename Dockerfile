# excaview: the render daemon, the operator client, the simulator and the load harness in one
# image (docs/DEPLOY.md). Two stages: the build stage compiles with the same scripts CI runs;
# the runtime stage holds only the binaries, the assets and the shared libraries they link
# (scripts/runtime-packages). Written for the legacy builder as well as BuildKit: no
# RUN --mount, no heredocs.
#
#   docker build --network=host -t excaview .
#   docker run --rm --network host excaview                  # daemon on 0.0.0.0:50051, 2048 px rig
#   docker run --rm --network host excaview excaview-sim replay --server 127.0.0.1:50051

# ---- build --------------------------------------------------------------------------------
FROM debian:bookworm-slim AS build
ARG DEBIAN_FRONTEND=noninteractive
WORKDIR /src
# The packages first, in a layer of their own: it stays cached while only sources change.
COPY scripts/setup scripts/setup
RUN scripts/setup && rm -rf /var/lib/apt/lists/*
COPY . .
# A one-off build in a fresh container gains nothing from ccache; the tests are not shipped.
# excaview-bench is built where the tree has it (bench/CMakeLists.txt).
ARG EXCAVIEW_JOBS=2
# auto builds for x86-64-v3 when the building machine has it (CMakeLists.txt); such an image
# refuses to start on an older CPU. --build-arg EXCAVIEW_ARCH=default: an image for any x86-64.
ARG EXCAVIEW_ARCH=auto
ENV CCACHE_DISABLE=1
RUN set -eu; \
    targets="excaview-server excaview-view excaview-sim"; \
    if grep -qs 'add_executable(excaview-bench' bench/CMakeLists.txt; then targets="$targets excaview-bench"; fi; \
    EXCAVIEW_BUILD_DIR=/src/build EXCAVIEW_JOBS="$EXCAVIEW_JOBS" EXCAVIEW_CMAKE_ARGS="-DEXCAVIEW_BUILD_TESTS=OFF -DEXCAVIEW_ARCH=$EXCAVIEW_ARCH" \
      scripts/build $targets; \
    mkdir -p /out/bin; \
    for t in $targets; do cp "$(find build -maxdepth 2 -type f -name "$t")" /out/bin/; done; \
    strip --strip-debug /out/bin/*; \
    scripts/runtime-packages --check /out/bin/*; \
    rm -rf build

# ---- runtime ------------------------------------------------------------------------------
FROM debian:bookworm-slim
ARG DEBIAN_FRONTEND=noninteractive
COPY scripts/runtime-packages /tmp/runtime-packages
RUN apt-get update -qq \
 && apt-get install -y -qq --no-install-recommends $(/tmp/runtime-packages) \
 && rm -rf /var/lib/apt/lists/* /tmp/runtime-packages
# A fixed uid, so that volumes and runAsNonRoot policies can name it. /var/cache/excaview
# holds the simulated recordings (rendered on first use); a named volume there keeps them.
RUN useradd --system --uid 10001 --user-group --create-home --home-dir /home/excaview --shell /usr/sbin/nologin excaview \
 && mkdir -p /var/cache/excaview \
 && chown excaview:excaview /var/cache/excaview
COPY --from=build /out/bin/ /usr/local/bin/
# The rig files and the machine model: every program finds them through EXCAVIEW_ASSETS
# (sim::DefaultAssetsDir), as the source folder they were built in is not in this image.
COPY assets/ /opt/excaview/assets/
# Fails the build, not the first run, when a library is missing from scripts/runtime-packages.
RUN if ldd /usr/local/bin/excaview-* | grep 'not found'; then \
      echo "missing shared libraries: add their packages to scripts/runtime-packages" >&2; exit 1; \
    fi \
 && for p in /usr/local/bin/excaview-*; do "$p" --help >/dev/null; done

ENV EXCAVIEW_ASSETS=/opt/excaview/assets \
    XDG_CACHE_HOME=/var/cache \
    EXCAVIEW_RIG=/opt/excaview/assets/sim_rig/rig.yaml \
    EXCAVIEW_PORT=50051
USER 10001:10001
WORKDIR /home/excaview
EXPOSE 50051
# grpc.health.v1 on the daemon's own port: EXCAVIEW_PORT must match the port it listens on.
# Exit code 1 for any failure (Docker reserves 2).
HEALTHCHECK --interval=10s --timeout=5s --start-period=60s --retries=3 \
  CMD excaview-view --health --server "127.0.0.1:${EXCAVIEW_PORT}" || exit 1
# The daemon on the network, waiting for a machine (a real one, or `excaview-sim replay`).
# A shell only to read the two variables; exec leaves the daemon as PID 1, so that it gets
# SIGTERM from `docker stop` and shuts down cleanly within 2 s.
CMD ["/bin/sh", "-c", "exec excaview-server --rig \"$EXCAVIEW_RIG\" --listen \"0.0.0.0:$EXCAVIEW_PORT\""]
