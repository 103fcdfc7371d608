# One image for every role of a SubCDM run; the role is the command:
#   docker run subcdm world | gate | agent | agents | orchestrator | router | acl
# (deploy/entrypoint.sh). Build from the repository root:
#   docker build -f deploy/Dockerfile -t subcdm .
# deploy/containers.sh builds it with podman and no registry: BASE is then a
# Debian image made with mmdebstrap, and pip installs from cached wheels
# (PIP_NO_INDEX=1, PIP_FIND_LINKS=/wheels, a volume of the build).
ARG BASE=python:3.11-slim
FROM ${BASE}
# unset unless given: pip then uses PyPI
ARG PIP_NO_INDEX
ARG PIP_FIND_LINKS

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PATH=/opt/subcdm/venv/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin

WORKDIR /opt/subcdm
RUN useradd --uid 10001 --user-group --home-dir /home/subcdm --create-home subcdm \
 && mkdir -p /results && chown subcdm:subcdm /results
# The dependencies (and what builds the project) first, in a layer of their
# own: it stays cached while only the code changes. With the cluster extra
# (Dask), so the image can also run `dask scheduler` and `dask worker` for
# `subcdm sweep --cluster` (deploy/k8s/dask.yaml).
COPY pyproject.toml ./
RUN python3 -m venv /opt/subcdm/venv \
 && python3 -c 'import tomllib; p = tomllib.load(open("pyproject.toml", "rb")); print("\n".join(p["project"]["dependencies"] + p["project"]["optional-dependencies"]["cluster"] + p["build-system"]["requires"] + ["wheel"]))' > requirements.txt \
 && pip install -r requirements.txt
COPY README.md ./
COPY core ./core
COPY agent ./agent
COPY world ./world
COPY orchestrator ./orchestrator
COPY subcdm ./subcdm
RUN pip install --no-deps --no-build-isolation .
COPY deploy/entrypoint.sh /usr/local/bin/subcdm-entrypoint

# The entrypoint starts as root only to hand the process its credential file
# (a compose secret is a bind mount of a 0600 file the host owns), then runs it
# as uid 10001 (deploy/entrypoint.sh). Kubernetes runs it as 10001 from the start.
WORKDIR /home/subcdm
# The orchestrator writes its results to /results: compose and Kubernetes mount
# a directory there. (No VOLUME: each container of the image would leave an
# anonymous volume behind after `down`.)
# the router role (python -m subcdm.orchestrator.deployment.router) listens here;
# `dask scheduler` on 8786 (and its HTTP server on 8787)
EXPOSE 7447 8786 8787
ENTRYPOINT ["subcdm-entrypoint"]
CMD ["help"]
