#!/usr/bin/env bash
# Usage: ensure-debian.sh COMMAND PACKAGE...
# Two tests drive Debian programs: the dashboard's Chromium (through Playwright, no browser
# download) and Blender (it opens the animation export). Install the packages when COMMAND or
# one of them is missing and we may (root with apt). Under CI=true a program that cannot be
# had fails here; elsewhere the tests that need it skip.
set -u
command=$1; shift
installed() {
    command -v "$command" >/dev/null 2>&1 || return 1
    command -v dpkg-query >/dev/null 2>&1 || return 0
    for package in "$@"; do
        dpkg-query -W -f='${Status}' "$package" 2>/dev/null | grep -q "ok installed" || return 1
    done
}
installed "$@" && exit 0
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq >/dev/null 2>&1 || true
    apt-get install -y -qq "$@" >/dev/null 2>&1 || echo "ensure-debian: could not install $*"
fi
installed "$@" && exit 0
case "${CI:-}" in
    1|true|TRUE|yes) echo "ensure-debian: $command is missing"; exit 1 ;;
esac
exit 0
