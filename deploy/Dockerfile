# One image for every role of a SubCDM run; the role is the command:
#   docker run subcdm world | gate | agent | agents | orchestrator | router | acl
# (deploy/entrypoint.sh). Build from the repository root:
#   docker build -f deploy/Dockerfile -t subcdm .
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /opt/subcdm
COPY pyproject.toml README.md ./
COPY core ./core
COPY agent ./agent
COPY world ./world
COPY orchestrator ./orchestrator
RUN pip install . \
 && useradd --system --uid 10001 --home-dir /home/subcdm --create-home subcdm \
 && mkdir -p /results && chown subcdm /results
COPY deploy/entrypoint.sh /usr/local/bin/subcdm-entrypoint

USER 10001
WORKDIR /home/subcdm
# the orchestrator writes its results here
VOLUME ["/results"]
# the router role (python -m orchestrator.deployment.router) listens here
EXPOSE 7447
ENTRYPOINT ["subcdm-entrypoint"]
CMD ["help"]
