#!/usr/bin/env bash
# The dashboard test drives Debian's Chromium through Playwright (no browser download).
# Install it when it is missing and we may (root with apt); otherwise that test skips.
set -u
command -v chromium >/dev/null 2>&1 && exit 0
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq >/dev/null 2>&1 || true
    apt-get install -y -qq chromium >/dev/null 2>&1 || echo "note: could not install chromium"
fi
exit 0
