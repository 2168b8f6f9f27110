# shelfscan: the core service with its localization plugins, one image for every role
# (API, worker, migration, nightly report); the command picks the role.
#
# Build from the repository root:
#   docker build -f deploy/docker/Dockerfile -t shelfscan:0.1.0 .
# The LLRP collector (plugins/llrp) is GPL-3.0; it is left out by default so the image stays
# Apache-2.0. Add it with --build-arg PLUGINS="plugins/mrl plugins/hologram plugins/threedloc plugins/llrp".

ARG PYTHON_IMAGE=python:3.11.11-slim-bookworm

FROM ${PYTHON_IMAGE} AS build
ARG PLUGINS="plugins/mrl plugins/hologram plugins/threedloc"
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1
WORKDIR /src
# Every dependency ships manylinux wheels, so no compiler is needed even here.
RUN python -m venv /opt/shelfscan
COPY pyproject.toml README.md ./
COPY services ./services
COPY plugins ./plugins
# The plugins declare "shelfscan" as a dependency: installing the core in the same call lets pip
# resolve it from the source tree instead of an index.
# hadolint ignore=SC2086
RUN /opt/shelfscan/bin/pip install --no-cache-dir . ${PLUGINS} \
 && /opt/shelfscan/bin/pip uninstall --yes pip setuptools wheel

FROM ${PYTHON_IMAGE}
LABEL org.opencontainers.image.title="shelfscan" \
      org.opencontainers.image.description="RFID shelf scans to 3D item positions" \
      org.opencontainers.image.licenses="Apache-2.0"
ENV PATH=/opt/shelfscan/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    SHELFSCAN_MIGRATIONS_DIR=/opt/shelfscan/migrations
RUN groupadd --system --gid 10001 shelfscan \
 && useradd --system --uid 10001 --gid shelfscan --home-dir /var/lib/shelfscan --create-home \
      --shell /usr/sbin/nologin shelfscan \
 && install -d -o shelfscan -g shelfscan /var/lib/shelfscan/reports /var/lib/shelfscan/uploads
COPY --from=build /opt/shelfscan /opt/shelfscan
COPY migrations /opt/shelfscan/migrations
USER 10001:10001
WORKDIR /var/lib/shelfscan
EXPOSE 8000
# The API's liveness; worker containers override or disable it (deploy/compose.yaml).
HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
  CMD ["python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4)"]
ENTRYPOINT ["shelfscan"]
CMD ["serve", "--host", "0.0.0.0", "--port", "8000"]
