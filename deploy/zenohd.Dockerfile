# A zenohd router image where no registry is reachable (deploy/containers.sh):
# the zenohd that deploy/build-zenohd.sh builds (the Zenoh version of the Python
# package, TCP linger 0), on the same Debian base as the subcdm image. It takes
# the official eclipse/zenoh image's arguments (compose.yaml: -c CONFIG).
#   podman build -f deploy/zenohd.Dockerfile --build-arg BASE=... CONTEXT_WITH_zenohd
ARG BASE
FROM ${BASE}
COPY zenohd /usr/local/bin/zenohd
ENV RUST_LOG=info
EXPOSE 7447
ENTRYPOINT ["/usr/local/bin/zenohd"]
