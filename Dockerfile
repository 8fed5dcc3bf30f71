# Sieve on Debian 12: installs the project's package list (scripts/packages.txt, the same list
# scripts/install_deps.sh reads), builds in Release for x86-64-v3 (-DSIEVE_NATIVE=OFF), and serves.
#   docker build -t sieve .
#   docker build --build-arg SIEVE_TESTS=all -t sieve .       # also builds and runs the tests
#   docker run --rm -p 8080:8080 sieve                        # the shipped default model (models/default.ckpt)
#   docker run --rm -p 8080:8080 sieve serve --init-random --host 0.0.0.0
# SIEVE_TESTS: off (the default) builds the programs only; all also builds the test suite and
# runs every test that needs neither the npm tools nor a container engine (the suite alone
# takes about 15 minutes on 2 cores). Without a Docker engine, scripts/build_image.sh builds
# this image with podman (`scripts/build_image.sh --podman run ...` runs it); the test
# tests/container/image_test.sh builds it with the defaults and checks that it serves.
# The same image runs every role of a multi-replica deployment (scripts/docker_entrypoint.sh):
# `replica` (sieve serve on a shared PostgreSQL job store), `postgres` (the database) and
# `proxy` (HAProxy); deploy/compose.yaml puts two replicas behind the proxy (docs/replicas.md).
# Inside a container the server must listen on 0.0.0.0 to be reachable from the host; it
# stays on 127.0.0.1 by default everywhere else. Give it an API key file for anything public.
FROM debian:12

ENV DEBIAN_FRONTEND=noninteractive
WORKDIR /opt/sieve
# The package list first, so the apt layer is cached across source changes.
COPY scripts/packages.txt scripts/install_deps.sh scripts/
RUN bash scripts/install_deps.sh \
 && rm -rf /var/lib/apt/lists/*

COPY . .
ARG SIEVE_TESTS=off
RUN case "$SIEVE_TESTS" in off|all) ;; *) echo "SIEVE_TESTS is off or all, not '$SIEVE_TESTS'" >&2; exit 2 ;; esac \
 && cmake -S . -B build -DCMAKE_BUILD_TYPE=Release -DSIEVE_NATIVE=OFF \
          -DSIEVE_BUILD_TESTS="$([ "$SIEVE_TESTS" = all ] && echo ON || echo OFF)" \
 && cmake --build build -j "$(nproc)" \
 && if [ "$SIEVE_TESTS" = all ]; then \
      cd build && ctest --output-on-failure -j "$(nproc)" -LE container -E "server_contract|server_clients"; \
    fi

# A non-root user; models/ and the data directory are read from / written to the image tree.
RUN useradd --system --home /opt/sieve sieve && mkdir -p /var/lib/sieve && chown sieve /var/lib/sieve
USER sieve
ENV SIEVE_HOME=/opt/sieve
EXPOSE 8080
# The server roles answer /v1/health; the database and the proxy have their own checks
# (deploy/compose.yaml), so this one passes for them.
HEALTHCHECK --interval=10s --timeout=2s --start-period=60s \
  CMD [ "$(cat /proc/1/comm)" != sieve ] || curl -sf http://127.0.0.1:8080/v1/health || exit 1
EXPOSE 5432
ENTRYPOINT ["/opt/sieve/scripts/docker_entrypoint.sh"]
CMD ["serve", "--host", "0.0.0.0", "--port", "8080", "--data-dir", "/var/lib/sieve"]
