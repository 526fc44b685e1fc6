#!/usr/bin/env bash
# Local stand-ins for the Dockerfile's two public base images, for a host
# whose container registry is out of reach but Debian's mirror is not (as on
# the machines odah is developed on). Builds, with debootstrap and podman:
#   localhost/debian:trixie-slim        Debian 13, minbase
#   localhost/rust:1.95-slim-trixie     the same with gcc, this host's Rust
#                                       toolchain (rustup's stable) in /usr/local
#                                       and this host's CA certificates
# then:  podman build --format docker --build-arg BASE_IMAGE=localhost/debian:trixie-slim \
#            --build-arg RUST_IMAGE=localhost/rust:1.95-slim-trixie -t odah .
# Run as root. Usage: tools/container-bases.sh [WORKDIR]   (default /var/tmp/odah-bases)
set -euo pipefail
work=${1:-/var/tmp/odah-bases}
mirror=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
toolchain=${RUST_TOOLCHAIN_DIR:-$(rustc --print sysroot)}
mkdir -p "$work"
slim() { # drop what a slim image drops: package caches, docs, man pages
    rm -rf "$1"/var/cache/apt/archives/*.deb "$1"/var/lib/apt/lists/* \
        "$1"/usr/share/doc/* "$1"/usr/share/man/* "$1"/usr/share/locale/*
}
if [ ! -d "$work/base" ]; then
    debootstrap --variant=minbase trixie "$work/base.part" "$mirror"
    slim "$work/base.part"
    mv "$work/base.part" "$work/base"
fi
tar -C "$work/base" -c . | podman import - localhost/debian:trixie-slim
if [ ! -d "$work/rust" ]; then
    debootstrap --variant=minbase --include=gcc,libc6-dev,ca-certificates trixie "$work/rust.part" "$mirror"
    mkdir -p "$work/rust.part/usr/local/rust"
    cp -a "$toolchain"/. "$work/rust.part/usr/local/rust/"
    for b in cargo rustc rustdoc; do ln -sf ../rust/bin/$b "$work/rust.part/usr/local/bin/$b"; done
    slim "$work/rust.part"
    mv "$work/rust.part" "$work/rust"
fi
# cargo fetches crates over TLS: trust what this host trusts (a proxy's CA too).
cp /etc/ssl/certs/ca-certificates.crt "$work/rust/etc/ssl/certs/ca-certificates.crt"
tar -C "$work/rust" -c . | podman import - localhost/rust:1.95-slim-trixie
podman run --rm localhost/rust:1.95-slim-trixie cargo --version
