#!/usr/bin/env bash
# check_install.sh BUILD_DIR [SOURCE_DIR]: the install tree of a gateway machine, checked against itself.
#
# Installs BUILD_DIR with `cmake --install --prefix /usr` into a temporary DESTDIR (and once more
# with /usr/local, to see the units follow the prefix), then checks the installed units:
#   - every path they name exists in the tree, resolved under DESTDIR: ExecStart programs (and
#     executable), EnvironmentFile= (or its .example), --config (or its .example), the web root
#     (with index.html), CYCLONEDDS_URI, Documentation=, Assert/ConditionPathExists=;
#   - no @VAR@ is left and nothing names the build or source tree; the programs carry no RUNPATH
#     into them;
#   - the sysusers file parses (systemd-sysusers --dry-run) and the udev rule is well formed and
#     agrees with the units (dialout, feeder-bridge@.service);
#   - the installed command lines run: feeder-gateway as its unit starts it (on a DDS domain of
#     its own, with the installed cyclonedds.xml) answers /healthz and serves the dashboard,
#     and feeder-bridge accepts its unit's options;
#   - `systemd-analyze verify` passes on the units, and `systemd-analyze security` rates them
#     at most FEEDER_MAX_EXPOSURE (default 3.0 of 10).
# Each checker is also run once on a deliberately broken copy, which it must reject, so a check
# that can no longer fail is noticed. Exit 0 when all pass, 1 otherwise. KEEP=1 keeps the tree.
set -uo pipefail

die() { echo "check_install: $*" >&2; exit 1; }
[ $# -ge 1 ] || die "usage: $0 BUILD_DIR [SOURCE_DIR]"
BUILD=$(cd "$1" && pwd) || die "no build dir $1"
SRC=$(cd "${2:-$(dirname "$0")/../..}" && pwd) || die "no source dir"
MAX_EXPOSURE=${FEEDER_MAX_EXPOSURE:-3.0}
WORK=$(mktemp -d "${TMPDIR:-/tmp}/feeder-deploy.XXXXXX") || die "mktemp"
GATEWAY_PID=""
# cmake --install writes BUILD/install_manifest.txt: the one of a real install (what
# `xargs rm < install_manifest.txt` uninstalls) is put aside and back, not replaced by ours
MANIFEST=$BUILD/install_manifest.txt
[ -e "$MANIFEST" ] && mv "$MANIFEST" "$WORK/install_manifest.saved"
cleanup() {
    if [ -n "$GATEWAY_PID" ]; then kill "$GATEWAY_PID" 2>/dev/null; wait "$GATEWAY_PID" 2>/dev/null; fi
    rm -f "$MANIFEST"
    [ -e "$WORK/install_manifest.saved" ] && mv "$WORK/install_manifest.saved" "$MANIFEST"
    if [ "${KEEP:-0}" = 1 ]; then echo "check_install: tree kept in $WORK"; else rm -rf "$WORK"; fi
}
trap cleanup EXIT

FAILS=0
fail() { echo "FAIL: $*"; FAILS=$((FAILS + 1)); }
pass() { echo "ok:   $*"; }

CMAKE=${CMAKE:-cmake}
# the install folders as this build has them (cache variables of cmake/install.cmake), under PREFIX
cache_dir() {  # VARIABLE DEFAULT PREFIX: the folder relative to the root
    local v
    v=$(sed -n "s/^$1:[A-Z]*=//p" "$BUILD/CMakeCache.txt" 2>/dev/null)
    v=${v:-$2}
    case $v in /*) echo "${v#/}" ;; *) echo "${3#/}/$v" ;; esac
}
UNITDIR=$(cache_dir FEEDER_SYSTEMD_UNITDIR lib/systemd/system /usr)
SYSUSERSDIR=$(cache_dir FEEDER_SYSUSERSDIR lib/sysusers.d /usr)
UDEVRULESDIR=$(cache_dir FEEDER_UDEVRULESDIR lib/udev/rules.d /usr)
UNITS=(feeder-gateway.service feeder-bridge@.service feeder.target feeder-backup.service feeder-backup.timer)
INSTANCE=ttyUSB0                  # the instance the template is checked with

install_tree() {  # PREFIX DESTDIR LOG
    if ! DESTDIR="$2" "$CMAKE" --install "$BUILD" --prefix "$1" --strip >"$3" 2>&1; then
        cat "$3"
        die "cmake --install $BUILD --prefix $1 failed (are all programs built? cmake --build $BUILD)"
    fi
}

# ---- the path checker -------------------------------------------------------------------------

# values of KEY= in a unit file (one per line), with the template's %i/%I given INSTANCE
unit_values() { sed -n "s/^$2=//p" "$1" | sed "s/%[iI]/$INSTANCE/g"; }

# PATH (absolute, as the unit names it) exists under ROOT, or as PATH.example (a file the admin
# makes from the example: farm.json, bridge-ttyUSB0.env)
exists_or_example() { [ -e "$1$2" ] || [ -e "$1$2.example" ]; }

# check_units ROOT UNIT_FOLDER PREFIX ETC: prints FAIL lines, returns their count
check_units() {
    local root=$1 dir=$2 prefix=$3 etc=$4 n=0 u f v exe w prev web
    local -a words
    bad() { echo "FAIL: $*"; n=$((n + 1)); }
    for u in "${UNITS[@]}"; do
        f=$dir/$u
        [ -f "$f" ] || { bad "$u: not installed in ${dir#"$root"}"; continue; }
        grep -n '@[A-Za-z_]*@' "$f" | sed "s|^|FAIL: $u: not configured: |" && n=$((n + 1))
        grep -nF -e "$BUILD" -e "$SRC" "$f" | sed "s|^|FAIL: $u: names the build or source tree: |" && n=$((n + 1))
        while IFS= read -r v; do
            read -r -a words <<<"$v"
            exe=${words[0]}
            while [[ $exe == [-@+!:]* ]]; do exe=${exe:1}; done  # systemd's ExecStart prefixes
            case $exe in
                "$prefix"/bin/*) ;;
                *) bad "$u: ExecStart $exe is not in $prefix/bin" ;;
            esac
            [ -f "$root$exe" ] && [ -x "$root$exe" ] || bad "$u: ExecStart $exe: no such program in the tree"
            prev=""
            for w in "${words[@]:1}"; do
                case $w in
                    /dev/*) ;;                                  # the line's tty: the machine's, not ours
                    /*) if [ "$prev" = --web ]; then
                            web=$w
                            if [ -d "$SRC/web/dist" ]; then
                                [ -f "$root$web/index.html" ] || bad "$u: --web $web: no index.html in the tree"
                            else
                                echo "note: $u: web/dist not built, --web $web not checked"
                            fi
                        else
                            exists_or_example "$root" "$w" || bad "$u: ${prev:-argument} $w: not in the tree (nor $w.example)"
                        fi ;;
                esac
                prev=$w
            done
        done < <(unit_values "$f" ExecStart)
        if [ "$u" = feeder-gateway.service ]; then
            grep -q -- "--config $etc/feeder/farm.json" "$f" || bad "$u: --config is not $etc/feeder/farm.json"
        fi
        while IFS= read -r v; do
            v=${v#-}
            exists_or_example "$root" "$v" || bad "$u: EnvironmentFile $v: not in the tree (nor $v.example)"
            case $v in "$etc"/feeder/*) ;; *) bad "$u: EnvironmentFile $v is not in $etc/feeder" ;; esac
        done < <(unit_values "$f" EnvironmentFile)
        while IFS= read -r v; do
            case $v in
                CYCLONEDDS_URI=file://*)
                    v=${v#CYCLONEDDS_URI=file://}
                    [ -f "$root$v" ] || bad "$u: CYCLONEDDS_URI $v: not in the tree"
                    [ "$v" = "$etc/feeder/cyclonedds.xml" ] || bad "$u: CYCLONEDDS_URI is not $etc/feeder/cyclonedds.xml" ;;
                CYCLONEDDS_URI=*) bad "$u: CYCLONEDDS_URI is not a file:// URI" ;;
            esac
        done < <(unit_values "$f" Environment)
        while IFS= read -r v; do
            for w in $v; do
                case $w in file://*) [ -f "$root${w#file://}" ] || bad "$u: Documentation $w: not in the tree" ;; esac
            done
        done < <(unit_values "$f" Documentation)
        while IFS= read -r v; do
            v=${v#|}; v=${v#!}
            case $v in /var/lib/*) continue ;; esac   # state, made by the services at run time
            exists_or_example "$root" "$v" || bad "$u: condition path $v: not in the tree (nor $v.example)"
        done < <(unit_values "$f" '\(Assert\|Condition\)PathExists')
    done
    return $n
}

# ---- the udev rule ------------------------------------------------------------------------------

# lint_udev RULES UNIT_FOLDER: keys, operators and quoting of every rule (also the commented
# examples), GOTO/LABEL pairs, and the rule's agreement with the units
lint_udev() {
    python3 - "$1" "$2" <<'EOF'
import os, re, sys
path, unitdir = sys.argv[1], sys.argv[2]
MATCH = {"ACTION", "DEVPATH", "KERNEL", "KERNELS", "SUBSYSTEM", "SUBSYSTEMS", "DRIVER", "DRIVERS",
         "ATTR", "ATTRS", "SYSCTL", "ENV", "CONST", "TAG", "TAGS", "TEST", "PROGRAM", "RESULT",
         "NAME", "SYMLINK"}
ASSIGN = {"NAME", "SYMLINK", "OWNER", "GROUP", "MODE", "SECLABEL", "ATTR", "SYSCTL", "ENV", "TAG",
          "RUN", "LABEL", "GOTO", "IMPORT", "OPTIONS", "PROGRAM"}
token = re.compile(r'\s*([A-Z]+)(\{[^}]*\})?\s*(==|!=|\+=|-=|:=|=)\s*"((?:[^"\\]|\\.)*)"\s*(,|$)')
bad, gotos, labels, wants, group = [], set(), set(), [], None
for no, raw in enumerate(open(path), 1):
    line = raw.strip()
    example = bool(re.match(r"#[A-Z]+[{=!+:]", line))  # a commented-out rule: checked too
    if example:
        line = line[1:]
    if not line or line.startswith("#"):
        continue
    pos, toks = 0, []
    while pos < len(line):
        m = token.match(line, pos)
        if not m:
            bad.append(f"{no}: cannot parse at '{line[pos:pos + 30]}'")
            break
        key, attr, op, val = m.group(1), m.group(2), m.group(3), m.group(4)
        known = MATCH if op in ("==", "!=") else ASSIGN
        if key not in known:
            bad.append(f"{no}: {key}{op} is not a udev {'match' if op in ('==', '!=') else 'assignment'}")
        if key in ("ENV", "ATTR", "ATTRS", "SYSCTL") and not attr:
            bad.append(f"{no}: {key} needs {{name}}")
        toks.append((key, attr, op, val))
        pos = m.end()
        if m.group(5) == "" and pos < len(line):
            bad.append(f"{no}: missing comma before '{line[pos:pos + 30]}'")
            break
    for key, attr, op, val in toks:
        if key == "GOTO": gotos.add(val)
        if key == "LABEL": labels.add(val)
        if key == "GROUP" and not example: group = val
        if key == "ENV" and attr == "{SYSTEMD_WANTS}": wants.append((no, val))
for g in sorted(gotos - labels):
    bad.append(f"GOTO=\"{g}\" has no LABEL")
if group != "dialout":
    bad.append(f"GROUP is {group!r}, the bridge units run with SupplementaryGroups=dialout")
if not wants:
    bad.append("no ENV{SYSTEMD_WANTS}: plugging an adapter starts no bridge")
for no, w in wants:
    m = re.fullmatch(r"([A-Za-z0-9:_.-]+@)([A-Za-z0-9:_.%]*)(\.service)", w)
    if not m:
        bad.append(f"{no}: SYSTEMD_WANTS={w}: not a template instance (or an instance needing escapes)")
    elif not os.path.isfile(os.path.join(unitdir, m.group(1) + m.group(3))):
        bad.append(f"{no}: SYSTEMD_WANTS={w}: no {m.group(1) + m.group(3)} installed")
for b in bad:
    print(f"FAIL: {os.path.basename(path)}:{b}")
sys.exit(1 if bad else 0)
EOF
}

# ---- install ----------------------------------------------------------------------------------
DEST=$WORK/root
install_tree /usr "$DEST" "$WORK/install-usr.log"
pass "cmake --install --prefix /usr into DESTDIR $DEST"
echo "---- the tree (web/ and doc/ abridged)"
(cd "$DEST" && find . -type f ! -path './usr/share/feeder/web/assets/*' | sort | sed 's|^\.||')

# ---- paths ------------------------------------------------------------------------------------
out=$(check_units "$DEST" "$DEST/$UNITDIR" /usr /etc)
if [ -z "$out" ]; then pass "every path the units name is in the tree (prefix /usr: /usr/bin, /etc/feeder)"
else echo "$out"; FAILS=$((FAILS + $(grep -c '^FAIL' <<<"$out"))); fi
grep '^note' <<<"$out" || true

# the checker must catch a wrong path: a unit naming a program, an env file and a config that are not there
BROKEN=$WORK/broken-units
cp -r "$DEST/$UNITDIR" "$BROKEN"
sed -i -e 's|/usr/bin/feeder-gateway|/usr/bin/feeder-gateway-old|' -e 's|/etc/feeder/farm.json|/etc/feeder/farm.jsn|' \
    "$BROKEN/feeder-gateway.service"
sed -i -e 's|bridge-%I.env|bridge-%i-x.env|' "$BROKEN/feeder-bridge@.service"
nb=$(check_units "$DEST" "$BROKEN" /usr /etc | grep -c '^FAIL')
if [ "$nb" -ge 4 ]; then pass "the path check rejects a broken copy ($nb errors)"
else fail "the path check found only $nb of the >= 4 errors in a broken copy"; fi

# the units follow the install prefix: /usr/local gives /usr/local/bin and /usr/local/etc/feeder
DEST_LOCAL=$WORK/root-local
install_tree /usr/local "$DEST_LOCAL" "$WORK/install-usr-local.log"
out=$(check_units "$DEST_LOCAL" "$DEST_LOCAL/$(cache_dir FEEDER_SYSTEMD_UNITDIR lib/systemd/system /usr/local)" \
          /usr/local /usr/local/etc | grep '^FAIL')
if [ -z "$out" ]; then pass "with --prefix /usr/local the units name /usr/local/bin and /usr/local/etc/feeder"
else echo "$out"; FAILS=$((FAILS + $(grep -c '^FAIL' <<<"$out"))); fi
rm -rf "$DEST_LOCAL"

# ---- the rest of the tree -------------------------------------------------------------------------
for f in usr/bin/feeder-backup etc/feeder/cyclonedds.xml etc/feeder/farm.json.example etc/feeder/bridge-ttyUSB0.env.example \
         etc/feeder/gateway.env.example $SYSUSERSDIR/feeder.conf $UDEVRULESDIR/99-feeder-rs485.rules \
         usr/share/doc/shrimp_feeder/deploy.md; do
    [ -f "$DEST/$f" ] || fail "/$f: not installed"
done
for b in feeder-gateway feeder-bridge feederctl; do
    p=$DEST/usr/bin/$b
    [ -x "$p" ] || { fail "/usr/bin/$b: not installed"; continue; }
    if readelf -d "$p" 2>/dev/null | grep -E 'R(UN)?PATH' | grep -qF -e "$BUILD" -e "$SRC"; then
        fail "/usr/bin/$b: RUNPATH into the build tree"
    fi
    missing=$(ldd "$p" 2>/dev/null | grep 'not found')
    [ -z "$missing" ] || fail "/usr/bin/$b: libraries not found: $missing"
done
pass "programs installed, no RUNPATH into the build tree, libraries resolve"

if command -v systemd-sysusers >/dev/null; then
    mkdir -p "$WORK/sysusers-root"
    if out=$(systemd-sysusers --root="$WORK/sysusers-root" --dry-run "$DEST/$SYSUSERSDIR/feeder.conf" 2>&1) &&
        grep -q "user 'feeder'" <<<"$out"; then
        pass "sysusers.d/feeder.conf makes user feeder (systemd-sysusers --dry-run)"
    else
        echo "$out"; fail "sysusers.d/feeder.conf"
    fi
else
    echo "skip: systemd-sysusers not installed (Debian package systemd): sysusers file not parsed"
fi

if out=$(lint_udev "$DEST/$UDEVRULESDIR/99-feeder-rs485.rules" "$DEST/$UNITDIR"); then
    pass "99-feeder-rs485.rules is well formed and starts an installed feeder-bridge@.service"
else
    echo "$out"; FAILS=$((FAILS + $(grep -c '^FAIL' <<<"$out")))
fi
sed -e 's|^GROUP="dialout"|GROUP="dialuot"|' -e 's|feeder-bridge@%k|feeder-brigde@%k|' -e 's|SYMLINK+="feeder-\$env|SYMLINK+"feeder-$env|' \
    "$DEST/$UDEVRULESDIR/99-feeder-rs485.rules" >"$WORK/broken.rules"
nb=$(lint_udev "$WORK/broken.rules" "$DEST/$UNITDIR" | grep -c '^FAIL')
if [ "$nb" -ge 3 ]; then pass "the udev check rejects a broken copy ($nb errors)"
else fail "the udev check found only $nb of the 3 errors in a broken copy"; fi

# ---- the installed command lines, run -------------------------------------------------------------
# ExecStart expanded as systemd does: ${VAR} one word, $VAR split at blanks; Environment= first,
# then the EnvironmentFile (its .example here). Installed paths resolved under DESTDIR.
declare -A ENVV
load_env() {  # UNIT ENVFILE
    local l
    ENVV=()
    while IFS= read -r l; do ENVV[${l%%=*}]=${l#*=}; done < <(unit_values "$1" Environment)
    while IFS= read -r l; do
        case $l in ''|'#'*) ;; *) ENVV[${l%%=*}]=${l#*=} ;; esac
    done <"$2"
}
expand_exec() {  # UNIT: the words of its ExecStart, one per line
    local w name x
    local -a words
    read -r -a words <<<"$(unit_values "$1" ExecStart)"
    for w in "${words[@]}"; do
        if [[ $w =~ ^\$\{([A-Za-z_][A-Za-z0-9_]*)\}$ ]]; then
            printf '%s\n' "${ENVV[${BASH_REMATCH[1]}]-}"
        elif [[ $w =~ ^\$([A-Za-z_][A-Za-z0-9_]*)$ ]]; then
            name=${BASH_REMATCH[1]}
            for x in ${ENVV[$name]-}; do printf '%s\n' "$x"; done
        elif [[ $w == /dev/* ]]; then printf '%s\n' "$w"
        elif [[ $w == /* ]]; then printf '%s\n' "$DEST$w"
        else printf '%s\n' "$w"; fi
    done
}

http_get() {  # URL FILE: the body to FILE, the status code to stdout (python3: no curl needed)
    python3 - "$1" "$2" <<'EOF'
import sys, urllib.error, urllib.request
try:
    r = urllib.request.urlopen(sys.argv[1], timeout=10)
    code, body = r.status, r.read()
except urllib.error.HTTPError as e:
    code, body = e.code, e.read()
except Exception as e:
    code, body = f"none ({e})", b""
open(sys.argv[2], "wb").write(body)
print(code)
EOF
}

G=$DEST/$UNITDIR/feeder-gateway.service
cp "$DEST/etc/feeder/farm.json.example" "$DEST/etc/feeder/farm.json"   # what the admin does first
load_env "$G" "$DEST/etc/feeder/gateway.env.example"
ENVV[STATE_DIRECTORY]=$WORK/state/feeder
ENVV[FEEDER_LISTEN]=127.0.0.1:0
DOMAIN=$((201 + $$ % 31))   # a DDS domain of its own (other tests use 1..200): it meets no bridge
# the farm clock at 03:00 farm time, hours before the first meal: nothing is planned to start
ENVV[FEEDER_GATEWAY_OPTS]="--domain $DOMAIN --port-file $WORK/port --start-time $(date -u +%Y-%m-%d)T03:00:00+07:00"
mapfile -t CMD < <(expand_exec "$G")
mkdir -p "$WORK/state/feeder"
CYCLONEDDS_URI=file://$DEST${ENVV[CYCLONEDDS_URI]#file://} "${CMD[@]}" >"$WORK/gateway.log" 2>&1 &
GATEWAY_PID=$!
for _ in $(seq 100); do [ -s "$WORK/port" ] && break; kill -0 $GATEWAY_PID 2>/dev/null || break; sleep 0.1; done
if [ -s "$WORK/port" ]; then
    PORT=$(cat "$WORK/port")
    health=$(http_get "http://127.0.0.1:$PORT/healthz" "$WORK/healthz.json")
    [ "$health" = 200 ] || [ "$health" = 503 ] || fail "installed gateway: /healthz answered $health"
    if [ -d "$SRC/web/dist" ]; then
        code=$(http_get "http://127.0.0.1:$PORT/" "$WORK/index.html")
        [ "$code" = 200 ] && grep -qi '<html' "$WORK/index.html" || fail "installed gateway: / is not the dashboard ($code)"
    fi
    # feeder-backup on the running gateway's database
    if out=$(FEEDER_DB=$WORK/state/feeder/gateway.db FEEDER_BACKUP_DIR=$WORK/backup "$DEST/usr/bin/feeder-backup" 2>&1) &&
        [ "$(sqlite3 "$WORK"/backup/gateway-*.db 'PRAGMA application_id' 2>/dev/null)" != "" ]; then
        pass "feeder-backup copies the running gateway's database ($(sed 's|.*/||' <<<"$out"))"
    else
        echo "$out"; fail "feeder-backup on the running gateway"
    fi
    kill -TERM $GATEWAY_PID; wait $GATEWAY_PID; rc=$?; GATEWAY_PID=""
    [ $rc = 0 ] || fail "installed gateway: exit $rc after SIGTERM"
    [ -f "$WORK/state/feeder/gateway.db" ] || fail "installed gateway: no gateway.db in its state directory"
    # Cyclone's own lines (its warnings and errors, as the installed cyclonedds.xml asks) and DDS errors
    if grep -qE '^[0-9]+\.[0-9]+ \[[0-9]+\] |\[(error|critical)\].*(dds|DDS|[Cc]yclone)' "$WORK/gateway.log"; then
        echo "---- gateway log"; cat "$WORK/gateway.log"; fail "installed gateway: DDS warnings or errors in its log"
    else
        pass "feeder-gateway as its unit starts it: /healthz $health, dashboard served, DDS (domain $DOMAIN) with the installed cyclonedds.xml, clean stop"
    fi
else
    wait $GATEWAY_PID; GATEWAY_PID=""
    echo "---- ${CMD[*]}"; cat "$WORK/gateway.log"; fail "installed gateway did not start as its unit starts it"
fi

B=$DEST/$UNITDIR/feeder-bridge@.service
load_env "$B" "$DEST/etc/feeder/bridge-ttyUSB0.env.example"
ENVV[STATE_DIRECTORY]=$WORK/state/feeder/bridge-$INSTANCE
mapfile -t CMD < <(expand_exec "$B")
# --line-budget: parse every option, print the line budget and exit before opening the tty
if out=$("${CMD[@]}" --line-budget 2>&1) && grep -q '{' <<<"$out"; then
    pass "feeder-bridge accepts its unit's options (${CMD[*]#"$DEST"})"
else
    echo "---- ${CMD[*]} --line-budget"; echo "$out"; fail "feeder-bridge refuses its unit's command line"
fi

# ---- systemd-analyze ----------------------------------------------------------------------------
# `systemd-analyze verify` checks that ExecStart's program exists and is executable, on the real
# root unless --root is given: systemd 252 supports --root for verify, so the units are checked in
# their tree. Under --root it also needs the units they depend on by default (sysinit.target,
# basic.target, shutdown.target, network-online.target, multi-user.target...): the machine's own
# units are copied in beside ours. Warnings (an unknown key, a bad value) do not change its exit
# status, so any output counts as a failure. --recursive-errors=no: only our units' diagnostics.
if ! command -v systemd-analyze >/dev/null; then
    echo "skip: systemd-analyze not installed (Debian package systemd): units not verified"
else
    HOST_UNITS=""
    for d in /usr/lib/systemd/system /lib/systemd/system; do [ -f "$d/sysinit.target" ] && { HOST_UNITS=$d; break; }; done
    if [ -z "$HOST_UNITS" ] || ! systemd-analyze verify --help 2>&1 | grep -q -- '--root'; then
        echo "skip: systemd-analyze without --root or without the system's units: units not verified"
    else
        V=$WORK/verify-root
        cp -a "$DEST/." "$V/"
        cp -an "$HOST_UNITS/." "$V/$UNITDIR/"
        verify() { (cd "$WORK" && SYSTEMD_COLORS=0 systemd-analyze verify --root="$V" --man=no --recursive-errors=no \
                      feeder-gateway.service "feeder-bridge@$INSTANCE.service" feeder.target \
                      feeder-backup.service feeder-backup.timer 2>&1); }
        if out=$(verify) && [ -z "$out" ]; then
            pass "systemd-analyze verify --root: feeder-gateway.service feeder-bridge@$INSTANCE.service feeder.target feeder-backup.{service,timer}"
        else
            echo "$out"; fail "systemd-analyze verify"
        fi
        # it must catch a wrong path and a misspelt setting
        cp "$V/$UNITDIR/feeder-gateway.service" "$WORK/gateway.unit"
        sed -i -e 's|^ExecStart=/usr/bin/feeder-gateway|ExecStart=/usr/bin/feeder-gatway|' \
            -e 's|^ProtectHome=yes|ProtectHome=yes\nProtectHomee=yes|' "$V/$UNITDIR/feeder-gateway.service"
        out=$(verify)
        if grep -q 'feeder-gatway' <<<"$out" && grep -q 'ProtectHomee' <<<"$out"; then
            pass "systemd-analyze verify rejects a broken copy (missing program, unknown key)"
        else
            echo "$out"; fail "systemd-analyze verify did not report a missing program and an unknown key"
        fi
        cp "$WORK/gateway.unit" "$V/$UNITDIR/feeder-gateway.service"
        if systemd-analyze security --help 2>&1 | grep -q -- '--offline'; then
            for u in feeder-gateway.service "feeder-bridge@$INSTANCE.service" feeder-backup.service; do
                out=$(cd "$WORK" && SYSTEMD_COLORS=0 systemd-analyze security --offline=yes --root="$V" "$u" 2>&1)
                level=$(sed -n 's/.*Overall exposure level for [^:]*: \([0-9.]*\).*/\1/p' <<<"$out")
                if [ -n "$level" ] && awk -v a="$level" -v b="$MAX_EXPOSURE" 'BEGIN { exit !(a <= b) }'; then
                    pass "systemd-analyze security $u: exposure $level (at most $MAX_EXPOSURE)"
                else
                    echo "$out" | grep -v '✓'; fail "systemd-analyze security $u: exposure '${level:-?}' above $MAX_EXPOSURE"
                fi
            done
        fi
    fi
fi

echo "----"
if [ $FAILS -eq 0 ]; then echo "check_install: all checks passed"; exit 0; fi
echo "check_install: $FAILS failed"
exit 1
