#!/usr/bin/env bash
# Start the local PostgreSQL and Redis that the integration tests talk to, if they are down.
# On a developer or CI machine of this project both usually run already. Under CI=true a
# service that cannot be brought up fails here, with its name, instead of skipping tests later.
set -u
pg_up() { pg_isready -q -h 127.0.0.1 -p 5432; }
redis_up() { redis-cli -h 127.0.0.1 -p 6379 ping >/dev/null 2>&1; }

if command -v pg_isready >/dev/null 2>&1 && ! pg_up; then
    if command -v pg_ctlcluster >/dev/null 2>&1; then
        pg_ctlcluster --skip-systemctl-redirect "$(ls /etc/postgresql | head -n1)" main start \
            || echo "ensure-services: could not start PostgreSQL"
    fi
fi
if command -v redis-cli >/dev/null 2>&1 && ! redis_up; then
    if command -v redis-server >/dev/null 2>&1; then
        mkdir -p /var/lib/redis /var/log/redis
        redis-server --daemonize yes --bind 127.0.0.1 -::1 --port 6379 --save "" \
            --appendonly no --dir /var/lib/redis --logfile /var/log/redis/ci.log \
            || echo "ensure-services: could not start Redis"
    fi
fi

missing=""
for _ in $(seq 1 30); do
    missing=""
    { command -v pg_isready >/dev/null 2>&1 && pg_up; } || missing="$missing PostgreSQL"
    { command -v redis-cli >/dev/null 2>&1 && redis_up; } || missing="$missing Redis"
    [ -z "$missing" ] && exit 0
    sleep 1
done
echo "ensure-services: not reachable:$missing"
case "${CI:-}" in
    1|true|TRUE|yes) exit 1 ;;
esac
echo "ensure-services: the tests that need them will skip"
exit 0
