#!/bin/sh
# feeder-backup [DIR]: a consistent copy of the gateway's database, taken while the gateway runs.
# Installed as feeder-backup; run daily by feeder-backup.timer, or by hand before an update:
#   runuser -u feeder -- feeder-backup            # -> /var/lib/feeder/backup/gateway-<UTC time>.db
#   runuser -u feeder -- feeder-backup /mnt/usb   # somewhere else (writable by feeder)
# It uses SQLite's VACUUM INTO: one read transaction, so the copy is the database as of one
# instant, including what is still in the WAL (gateway.db-wal), without stopping the gateway or
# blocking its writes; the copy is compacted and in rollback-journal mode (the gateway switches
# it back to WAL when it opens it). The copy is checked (PRAGMA integrity_check) before it gets
# its final name. Copies older than FEEDER_BACKUP_KEEP_DAYS (default 14; 0 keeps all) are removed.
# Environment: FEEDER_DB (default /var/lib/feeder/gateway.db), FEEDER_BACKUP_DIR, FEEDER_BACKUP_KEEP_DAYS.
# Restoring: docs/deploy.md ("Backing up and restoring the database").
set -eu

db=${FEEDER_DB:-/var/lib/feeder/gateway.db}
dir=${1:-${FEEDER_BACKUP_DIR:-/var/lib/feeder/backup}}
keep=${FEEDER_BACKUP_KEEP_DAYS:-14}

err() { echo "feeder-backup: $*" >&2; exit 1; }
command -v sqlite3 >/dev/null 2>&1 || err "sqlite3 is not installed (apt-get install sqlite3)"
[ -f "$db" ] || err "no database $db"
case $dir in *"'"*) err "the folder's name must not contain a single quote: $dir" ;; esac
case $keep in ''|*[!0-9]*) err "FEEDER_BACKUP_KEEP_DAYS must be a number of days, got '$keep'" ;; esac
mkdir -p "$dir"

out="$dir/gateway-$(date -u +%Y%m%dT%H%M%SZ).db"
tmp="$out.tmp"
rm -f "$tmp"
trap 'rm -f "$tmp"' EXIT
# .timeout: wait up to 10 s for a moment the gateway holds a write lock that VACUUM INTO must not race
sqlite3 -bail -cmd ".timeout 10000" "$db" "VACUUM INTO '$tmp';" || err "VACUUM INTO $tmp failed"
check=$(sqlite3 -bail "$tmp" "PRAGMA integrity_check;") || err "cannot read the copy $tmp"
[ "$check" = ok ] || err "the copy fails its integrity check: $check"
mv "$tmp" "$out"
trap - EXIT
echo "feeder-backup: $out ($(wc -c <"$out") bytes)"

if [ "$keep" -gt 0 ]; then
    find "$dir" -maxdepth 1 -type f -name 'gateway-*.db' -mtime +"$keep" -print -delete |
        sed 's/^/feeder-backup: removed (older than '"$keep"' days) /'
fi
