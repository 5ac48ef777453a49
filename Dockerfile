# syntax=docker/dockerfile:1
# The cpgrl image: the actor, learner, broker and deploy binaries in /opt/cpgrl/bin, the
# configs/ tree in /opt/cpgrl/configs, the non-root user cpgrl (uid/gid 10001).
# Build and tag it from the repository root with the tag configs/cluster/k8s/*.yaml use:
#
#   docker build -t cpgrl:latest .
#
# Builder: Rust 1.95.0, the toolchain the workspace is built and tested with (Cargo.toml's
# rust-version, the oldest the locked dependencies allow, is 1.91); protoc for the ONNX
# protobuf types of candle-onnx. Builder and runtime are
# both Debian bookworm, so the binaries find the same glibc and libfontconfig at run time.

FROM rust:1.95.0-bookworm AS build
# The learner's plots (plotters → font-kit) link libfontconfig and libfreetype; candle-onnx's
# build script runs protoc.
RUN apt-get update \
 && apt-get install -y --no-install-recommends pkg-config libfontconfig1-dev protobuf-compiler \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
COPY broker broker
COPY deploy deploy
COPY actor actor
COPY learner learner
COPY tests tests
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/usr/local/cargo/git \
    cargo build --release --locked -p actor -p learner -p broker -p deploy

FROM debian:bookworm-slim
# ca-certificates for TLS endpoints; libfontconfig1 and a font for the learner's plots.
RUN apt-get update \
 && apt-get install -y --no-install-recommends ca-certificates libfontconfig1 fonts-dejavu-core \
 && rm -rf /var/lib/apt/lists/*
RUN groupadd --system --gid 10001 cpgrl \
 && useradd --system --uid 10001 --gid cpgrl --home-dir /opt/cpgrl --no-create-home \
      --shell /usr/sbin/nologin cpgrl \
 && mkdir -p /data \
 && chown cpgrl:cpgrl /data
COPY --from=build /src/target/release/actor /src/target/release/learner /src/target/release/broker /src/target/release/deploy /opt/cpgrl/bin/
COPY configs /opt/cpgrl/configs
ENV PATH=/opt/cpgrl/bin:$PATH
WORKDIR /opt/cpgrl
USER cpgrl
