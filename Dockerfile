# odah for GPU hosts and clusters (docs/deploy/README.md):
#   docker build -t odah .            or   podman build --format docker -t odah .
#   docker run --rm --gpus all odah odah devices --require-gpu
# The run stage is Debian 13: its Mesa 25 lavapipe renders correctly on every
# CPU (README, "Software Vulkan"), so a node without a visible GPU driver still
# works, slowly, unless the job says --require-gpu.
ARG RUST_IMAGE=docker.io/library/rust:1.95-slim-trixie
ARG BASE_IMAGE=docker.io/library/debian:trixie-slim

FROM ${RUST_IMAGE} AS build
RUN apt-get update \
    && apt-get install -y --no-install-recommends glslang-tools \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
RUN cargo build --release --locked --bin odah \
    && strip -o /odah target/release/odah

FROM ${BASE_IMAGE}
# libvulkan1: the loader that finds a GPU's ICD (mounted by the NVIDIA
# container toolkit) or lavapipe's; ffmpeg: MP4 output; python3: the summary
# that scripts/device-check writes.
RUN apt-get update \
    && apt-get install -y --no-install-recommends libvulkan1 mesa-vulkan-drivers ffmpeg python3 \
    && rm -rf /var/lib/apt/lists/*
# NVIDIA_DRIVER_CAPABILITIES must include graphics, else the toolkit mounts
# CUDA but no Vulkan driver and odah would fall back to lavapipe.
# GALLIVM_PERF: what Mesa 25's lavapipe needs (odah refuses it otherwise).
ENV NVIDIA_VISIBLE_DEVICES=all \
    NVIDIA_DRIVER_CAPABILITIES=compute,graphics,utility \
    GALLIVM_PERF=no_aos_sampling \
    ODAH_CHECK_BIN=/usr/local/bin/odah
COPY --from=build /odah /usr/local/bin/odah
COPY scripts/device-check /opt/odah/scripts/device-check
WORKDIR /work
HEALTHCHECK --interval=5m --timeout=60s CMD ["odah", "devices"]
CMD ["odah", "--help"]
