#!/usr/bin/env bash
# The dashboard test drives Debian's Chromium through Playwright (no browser download).
# Install it when it is missing and we may (root with apt). Under CI=true a Chromium that
# cannot be had fails here; elsewhere that one test skips.
set -u
command -v chromium >/dev/null 2>&1 && exit 0
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq >/dev/null 2>&1 || true
    apt-get install -y -qq chromium >/dev/null 2>&1 || echo "ensure-chromium: could not install chromium"
fi
command -v chromium >/dev/null 2>&1 && exit 0
case "${CI:-}" in
    1|true|TRUE|yes) echo "ensure-chromium: chromium is missing"; exit 1 ;;
esac
exit 0
