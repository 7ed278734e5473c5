# syntax=docker/dockerfile:1
# Deployment-side image: siwnet-infer with the bundled demo model and camera, no PyTorch.
#
#   docker buildx build --platform linux/amd64,linux/arm64 -t siwnet-runtime:0.1.0 .
#   docker run --rm -v "$PWD/frames:/data:ro" siwnet-runtime:0.1.0   (siwnet-infer .)
#   docker run --rm siwnet-runtime:0.1.0 siwnet-stream SOURCE   (any console script)
#
# `make image` builds it with podman on a stand-in Debian base and checks its rows
# (docs/deployment.md).
# Every runtime dependency comes from requirements/deploy.lock (hash-pinned wheels for
# both architectures). The wheel is built by deploy/build_wheel.sh and installed by
# deploy/install.sh: the same scripts that tests/packaging/test_packaging.py runs.
# The base is pinned by tag; pin it by digest too where a registry is reachable:
# --build-arg PYTHON_IMAGE=python:3.11-slim-bookworm@sha256:...
ARG PYTHON_IMAGE=python:3.11-slim-bookworm

# Stage 1: the project's own wheel (pure Python, with the models and camera files).
FROM ${PYTHON_IMAGE} AS wheel
ENV PIP_NO_CACHE_DIR=1 \
    PIP_ROOT_USER_ACTION=ignore \
    PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
COPY deploy/build_wheel.sh deploy/build_wheel.sh
COPY requirements/build.lock requirements/build.lock
COPY pyproject.toml README.md ./
COPY package package
COPY commands commands
COPY runtime runtime
COPY calibration calibration
COPY labelled labelled
COPY training training
COPY export export
COPY synth synth
COPY models models
COPY cameras cameras
COPY stream stream
COPY fleet fleet
COPY batch batch
COPY profiler profiler
COPY web web
COPY ros ros
RUN sh deploy/build_wheel.sh /src requirements/build.lock /wheels

# Stage 2: the runtime. The lock, the install script and the wheel are mounted for the
# install only, so none of them (and no pip cache) ends up in a layer.
FROM ${PYTHON_IMAGE}
ARG VERSION=0.1.0
ARG REVISION=unknown
LABEL org.opencontainers.image.title="siwnet-runtime" \
      org.opencontainers.image.description="SIWNet winter road friction with a 90% interval from windshield camera frames (onnxruntime, CPU)" \
      org.opencontainers.image.version="${VERSION}" \
      org.opencontainers.image.revision="${REVISION}" \
      org.opencontainers.image.licenses="MIT" \
      org.opencontainers.image.base.name="docker.io/library/python:3.11-slim-bookworm"
ENV PIP_NO_CACHE_DIR=1 \
    PIP_ROOT_USER_ACTION=ignore \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1
RUN --mount=type=bind,source=deploy/install.sh,target=/tmp/install.sh \
    --mount=type=bind,source=requirements/deploy.lock,target=/tmp/deploy.lock \
    --mount=type=bind,from=wheel,source=/wheels,target=/tmp/wheels \
    sh /tmp/install.sh /opt/siwnet /tmp/deploy.lock /tmp/wheels/siwnet-*.whl \
    && groupadd --system --gid 10001 siwnet \
    && useradd --system --no-log-init --uid 10001 --gid 10001 --no-create-home --shell /usr/sbin/nologin siwnet
# The environment goes on PATH only now: install.sh runs `python3 -m pip`, and with
# /opt/siwnet/bin first on PATH python3 would be the environment's own interpreter, which
# has no pip.
ENV PATH=/opt/siwnet/bin:$PATH
# A trust policy (docs/signing.md): run only models and camera files signed by the fleet's key.
# An image that sets one needs the verifier in /opt/siwnet too (cryptography, the [signing] extra's
# part for a vehicle: `python3 -m pip --python /opt/siwnet/bin/python install 'cryptography>=42'`
# after install.sh, or locked beside the others), and the public key, baked in or mounted:
#   docker run -e SIWNET_TRUSTED_KEYS=/keys/fleet.pub -v "$PWD/keys:/keys:ro" IMAGE siwnet-stream ...
# ENV SIWNET_TRUSTED_KEYS=/etc/siwnet/fleet.pub
USER 10001:10001
WORKDIR /data
# A command, not an entrypoint: `docker run IMAGE siwnet-stream ...` or `siwnet ...` runs
# any of the project's console scripts; with no command, siwnet-infer on /data.
CMD ["siwnet-infer", "."]
