#!/usr/bin/env bash
# Soak test: mixed traffic against dms-server on 127.0.0.1 for SOAK_SECONDS (default 600) at
# SOAK_CONNS (default 256) connections, then the same range load against dms-server and nginx.
#
#   SOAK_SECONDS=600 SOAK_CONNS=256 scripts/soak.sh
#
# Traffic, all at once and bounded in time:
# - wrk, SOAK_CONNS connections: single chunk ranges, multipart ranges (three chunks), manifests,
#   listings, 304s (If-None-Match), on files that never change; only 200/206/304 are
#   expected, anything else is counted as unexpected;
# - a swapper replacing swap.dms atomically (write a temporary file, rename over) every 5 s, and
#   a checker fetching it whole: every answer must be 200 and one of the two versions, byte for
#   byte;
# - a corrupter dropping a corrupt file into the root every 30 s (random bytes, or a preamble with a
#   valid CRC claiming a 48 MB base layer, sparse): its manifest must be 500, the listing 200
#   without it;
# - slow readers (8 at about 10 KB/s, whole file: 200 and every byte) and stalled readers
#   (a small receive buffer, 1000 pipelined requests, i.e. 16 MB, never read) that the send
#   timeout must cut (the server runs with --send-timeout 10).
# Reported: unexpected status codes (must be 0), the server's RSS and open descriptors at start,
# middle and end, wrk's rate; then SOAK_RANGE_SECONDS (default 20) of the range part alone
# (single chunk ranges, SOAK_CONNS connections) against dms-server and nginx serving the same file.
# Loopback only. Needs wrk, nginx, curl, jq, python3 (installed with apt-get when missing and root).
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/range-bench-lib.sh
SOAK=${SOAK_SECONDS:-600}
CONNS=${SOAK_CONNS:-256}
RANGE_SECS=${SOAK_RANGE_SECONDS:-20}
DMS_PORT=${DMS_PORT:-18090}
NGINX_PORT=${NGINX_PORT:-18091}
WORKERS=$(nproc)

missing=()
for tool in wrk nginx curl jq python3; do command -v "$tool" >/dev/null || missing+=("$tool"); done
if [ ${#missing[@]} -gt 0 ]; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        echo "soak: installing ${missing[*]} (apt-get)"
        apt-get update -qq && apt-get install -y -qq "${missing[@]}" >/dev/null
    else
        echo "soak: missing ${missing[*]}: apt-get install -y ${missing[*]}" >&2
        exit 1
    fi
fi

cargo build --release -q -p dms-cli -p dms-server
WORK=$(mktemp -d /tmp/dms-soak.XXXXXX)
chmod 755 "$WORK"
ROOT=$WORK/root
mkdir -p "$ROOT" "$WORK/v"
PIDS=()
DMS_PID=""
cleanup() {
    for p in "${PIDS[@]}"; do kill "$p" 2>/dev/null || true; done
    [ -n "$DMS_PID" ] && kill -TERM "$DMS_PID" 2>/dev/null || true
    [ -f "$WORK/nginx.pid" ] && kill -QUIT "$(cat "$WORK/nginx.pid")" 2>/dev/null || true
    wait 2>/dev/null || true
    rm -rf "$WORK"
}
trap cleanup EXIT

target/release/dms encode builtin:cylinder -o "$ROOT/cylinder.dms" --quiet
target/release/dms encode builtin:grid -o "$ROOT/grid.dms" --quiet
cp "$ROOT/cylinder.dms" "$WORK/v/a.dms"
cp "$ROOT/grid.dms" "$WORK/v/b.dms"
cp "$WORK/v/a.dms" "$ROOT/swap.dms"
SUM_A=$(sha256sum < "$WORK/v/a.dms" | cut -d' ' -f1)
SUM_B=$(sha256sum < "$WORK/v/b.dms" | cut -d' ' -f1)

RUST_LOG=warn target/release/dms-server --root "$ROOT" --listen "127.0.0.1:$DMS_PORT" \
    --send-timeout 10 --max-connections 2048 2> "$WORK/server.log" &
DMS_PID=$!
BASE=http://127.0.0.1:$DMS_PORT
for _ in $(seq 100); do curl -sf "$BASE/healthz" >/dev/null && break; sleep 0.1; done

curl -sf "$BASE/v1/sequences/cylinder" > "$WORK/manifest.json"
ETAG=$(jq -r .etag "$WORK/manifest.json")
VSTREAM=$(jq -r .stream "$WORK/manifest.json")
{
    echo "local ranges = {"
    jq -r '.chunks[] | "  \"bytes=\(.offset)-\(.offset + .length - 1)\","' "$WORK/manifest.json"
    echo "}"
    echo "local etag = $(jq .etag "$WORK/manifest.json")"
    echo "local vstream = \"$VSTREAM\""
    cat <<'LUA'
-- One wrk thread's mix; responses cannot be matched to requests in wrk, so every request here
-- targets files that never change and must get 200, 206 or 304.
local threads = {}
function setup(thread)
    table.insert(threads, thread)
    thread:set("id", #threads)
end
function init(args)
    n = id * 7
    statuses = {}
    unexpected = 0
end
local s = "/v1/sequences/cylinder/stream"
function request()
    n = n + 1
    local k = n % 20
    local r = ranges[n % #ranges + 1]
    if k < 10 then
        return wrk.format("GET", (k % 2 == 0) and s or vstream, { ["Range"] = r })
    elseif k < 12 then
        local a, b, c = ranges[n % #ranges + 1], ranges[(n + 3) % #ranges + 1], ranges[(n + 7) % #ranges + 1]
        local spec = a .. "," .. b:sub(7) .. "," .. c:sub(7)
        return wrk.format("GET", s, { ["Range"] = spec })
    elseif k < 14 then
        return wrk.format("GET", (k == 12) and "/v1/sequences/cylinder" or "/v1/sequences/grid", { ["Accept-Encoding"] = "gzip" })
    elseif k == 14 then
        return wrk.format("GET", "/v1/sequences")
    elseif k < 18 then
        return wrk.format("GET", s, { ["If-None-Match"] = etag, ["Range"] = r })
    elseif k == 18 then
        -- (No HEAD here: wrk's parser would wait for the body a HEAD answer announces.)
        return wrk.format("GET", vstream, { ["Range"] = "bytes=0-31" })
    else
        return wrk.format("GET", "/v1/sequences/grid/stream", { ["Range"] = "bytes=0-31" })
    end
end
function response(status, headers, body)
    statuses[status] = (statuses[status] or 0) + 1
    if status ~= 200 and status ~= 206 and status ~= 304 then
        unexpected = unexpected + 1
    end
end
function done(summary, latency, requests)
    local total, all = 0, {}
    for _, t in ipairs(threads) do
        total = total + t:get("unexpected")
        for code, c in pairs(t:get("statuses")) do all[code] = (all[code] or 0) + c end
    end
    local line = ""
    for code, c in pairs(all) do line = line .. " " .. code .. ":" .. c end
    io.write(string.format("wrk statuses:%s\nwrk unexpected: %d\n", line, total))
end
LUA
} > "$WORK/mix.lua"

# The range part alone (for the nginx comparison): one chunk range per request, as loadtest.sh.
ranges_lua "$WORK/manifest.json" > "$WORK/ranges.lua"

sample() { # label
    local rss fds socks files
    rss=$(awk '/^VmRSS:/ {print $2}' "/proc/$DMS_PID/status")
    fds=$(ls "/proc/$DMS_PID/fd" | wc -l)
    # Sockets (connections, listeners) and files of the root (handles kept between requests,
    # at most 256, and files being served); the rest is the runtime's own (epoll, eventfd, logs).
    socks=$(find "/proc/$DMS_PID/fd" -lname 'socket:*' 2>/dev/null | wc -l)
    files=$(find "/proc/$DMS_PID/fd" -lname "$ROOT/*" 2>/dev/null | wc -l)
    printf '%-6s RSS %6d KiB   open fds %5d (sockets %4d, root files %3d)   (%s)\n' "$1" "$rss" "$fds" "$socks" "$files" "$(date -u +%T)" | tee -a "$WORK/samples.txt"
}

END=$(( $(date +%s) + SOAK ))
# Swapper: atomic replacement of swap.dms, alternating two versions.
( i=0; while [ "$(date +%s)" -lt "$END" ]; do
    i=$((i + 1)); src=$([ $((i % 2)) = 0 ] && echo a || echo b)
    cp "$WORK/v/$src.dms" "$ROOT/.swap.tmp" && mv -f "$ROOT/.swap.tmp" "$ROOT/swap.dms"
    echo "$i" > "$WORK/swaps"; sleep 5
  done ) & PIDS+=($!)
# Checker of the swapped file: 200 and exactly one of the two versions.
( ok=0; bad=0; while [ "$(date +%s)" -lt "$END" ]; do
    code=$(curl -s -m 10 -o "$WORK/swap.out" -w '%{http_code}' "$BASE/v1/sequences/swap/stream" || echo 000)
    sum=$(sha256sum < "$WORK/swap.out" | cut -d' ' -f1)
    if [ "$code" = 200 ] && { [ "$sum" = "$SUM_A" ] || [ "$sum" = "$SUM_B" ]; }; then ok=$((ok + 1)); else bad=$((bad + 1)); echo "swap: $code $sum" >> "$WORK/unexpected.log"; fi
    echo "$ok $bad" > "$WORK/swapcheck"; sleep 0.2
  done ) & PIDS+=($!)
# Corrupter: a new corrupt file every 30 s; its manifest must be 500 and the listing 200 without it.
( i=0; ok=0; bad=0; while [ "$(date +%s)" -lt "$END" ]; do
    i=$((i + 1))
    python3 - "$ROOT/.bad.tmp" "$ROOT/cylinder.dms" "$i" <<'PY'
import struct, sys, zlib, os
out, good, i = sys.argv[1], sys.argv[2], int(sys.argv[3])
with open(good, 'rb') as f:
    pre = bytearray(f.read(32))
if i % 2:
    # Valid preamble CRC, a 48 MB base layer claimed: must be refused without reading it.
    base = 32 + (48 << 20); size = base + 4096
    pre[8:16] = struct.pack('<Q', base); pre[16:24] = struct.pack('<Q', size)
    pre[28:32] = struct.pack('<I', zlib.crc32(bytes(pre[:28])))
    with open(out, 'wb') as f:
        f.write(pre); f.truncate(size)
else:
    with open(out, 'wb') as f:
        f.write(bytes(pre[:4]) + os.urandom(5000))
PY
    mv -f "$ROOT/.bad.tmp" "$ROOT/bad-$i.dms"
    for _ in 1 2 3; do
        m=$(curl -s -m 10 -o /dev/null -w '%{http_code}' "$BASE/v1/sequences/bad-$i" || echo 000)
        l=$(curl -s -m 10 -o "$WORK/list.json" -w '%{http_code}' "$BASE/v1/sequences" || echo 000)
        if [ "$m" = 500 ] && [ "$l" = 200 ] && ! grep -q "\"bad-$i\"" "$WORK/list.json"; then ok=$((ok + 1)); else bad=$((bad + 1)); echo "corrupt: manifest $m listing $l" >> "$WORK/unexpected.log"; fi
    done
    echo "$i $ok $bad" > "$WORK/corrupt"; sleep 30
  done ) & PIDS+=($!)
# Slow readers: 8 threads downloading the whole file at about 10 KB/s (1 KiB every 100 ms); each
# answer must be 200 with every byte.
python3 - "$DMS_PORT" "$((END - 10))" "$ROOT/cylinder.dms" "$WORK/slow" <<'PY' & PIDS+=($!)
import socket, sys, threading, time
port, end, path, out = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4]
want = open(path, "rb").read()
ok = [0] * 8
bad = [0] * 8
def reader(i):
    while time.time() < end:
        try:
            s = socket.create_connection(("127.0.0.1", port), timeout=30)
            s.sendall(b"GET /v1/sequences/cylinder/stream HTTP/1.1\r\nHost: soak\r\nConnection: close\r\n\r\n")
            data = b""
            while True:
                b = s.recv(1024)
                if not b:
                    break
                data += b
                time.sleep(0.1)
            s.close()
            head, _, body = data.partition(b"\r\n\r\n")
            good = head.startswith(b"HTTP/1.1 200 ") and body == want
        except OSError:
            good = False
        ok[i] += good
        bad[i] += not good
threads = [threading.Thread(target=reader, args=(i,)) for i in range(8)]
for t in threads:
    t.start()
while any(t.is_alive() for t in threads):
    with open(out, "w") as f:
        f.write(f"{sum(ok)} {sum(bad)}\n")
    time.sleep(1)
with open(out, "w") as f:
    f.write(f"{sum(ok)} {sum(bad)}\n")
PY
# Stalled readers: every 20 s, 4 sockets with a small receive buffer ask for 1000 whole files
# (more than the server's socket buffers hold) and never read; after 15 s each must have been
# closed by the server (send timeout 10 s).
python3 - "$DMS_PORT" "$END" "$WORK/stalled" <<'PY' & PIDS+=($!)
import socket, sys, time
port, end, out = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
closed = kept = 0
req = b"GET /v1/sequences/cylinder/stream HTTP/1.1\r\nHost: soak\r\n\r\n" * 1000
while time.time() + 25 < end:
    socks = []
    for _ in range(4):
        s = socket.socket()
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        s.connect(("127.0.0.1", port))
        s.sendall(req)
        socks.append(s)
    time.sleep(15)
    for s in socks:
        s.settimeout(2)
        eof = False
        try:
            # Drain what was buffered (a few MB at most): a closed connection ends; one still
            # served would keep sending (stop after 12 MB), one kept idle would time out.
            got = 0
            while got < 12 << 20:
                b = s.recv(1 << 16)
                if not b:
                    eof = True
                    break
                got += len(b)
        except ConnectionResetError:
            eof = True
        except socket.timeout:
            pass
        closed += eof
        kept += not eof
        s.close()
    with open(out, "w") as f:
        f.write(f"{closed} {kept}\n")
    time.sleep(5)
PY

sleep 5
sample start
( sleep $(( SOAK / 2 - 5 )); sample middle ) & PIDS+=($!)
echo "soak: ${SOAK}s of mixed traffic at $CONNS connections on $BASE ($WORKERS worker threads)"
timeout $((SOAK + 60)) wrk -t2 -c"$CONNS" -d"$((SOAK - 10))s" --timeout 10s -s "$WORK/mix.lua" "$BASE" > "$WORK/wrk.txt" 2>&1 || true
sample end
sleep 12   # let the last checks finish
grep -E "Requests/sec|Socket errors|Non-2xx|Latency|wrk " "$WORK/wrk.txt" || cat "$WORK/wrk.txt"

read -r sw_ok sw_bad < "$WORK/swapcheck"
read -r c_n c_ok c_bad < "$WORK/corrupt"
read -r st_closed st_kept < "$WORK/stalled" 2>/dev/null || { st_closed=0; st_kept=0; }
read -r slow_ok slow_bad < "$WORK/slow" 2>/dev/null || { slow_ok=0; slow_bad=1; }
wrk_bad=$(awk '/^wrk unexpected:/ {print $3}' "$WORK/wrk.txt"); wrk_bad=${wrk_bad:-missing}
echo "swaps: $(cat "$WORK/swaps"); swapped-file checks: $sw_ok ok, $sw_bad unexpected"
echo "corrupt files dropped: $c_n; checks: $c_ok ok, $c_bad unexpected"
echo "slow readers (10 KB/s): $slow_ok whole downloads ok, $slow_bad unexpected"
echo "stalled readers: $st_closed closed by the server, $st_kept still open after 15 s"
curl -s "$BASE/metrics" | grep -E '^dms_http_(requests_total\{route="(stream|manifest|list)",status="(5..|4..)"|connection_rejections_total|connections_open)' || true
UNEXPECTED=$(( ${wrk_bad/missing/1} + sw_bad + c_bad + slow_bad + st_kept ))
echo "UNEXPECTED STATUS CODES / ANSWERS: $UNEXPECTED"
[ -s "$WORK/unexpected.log" ] && head -20 "$WORK/unexpected.log"
echo "server ERROR log lines: $(grep -c ERROR "$WORK/server.log" || true) (one per corrupt file version expected: $c_n)"

# The range part alone, dms-server then nginx (same file, same connections), alternating twice.
nginx_conf "$WORK" "$ROOT" "$NGINX_PORT" "$WORKERS"
nginx -c "$WORK/nginx.conf" -p "$WORK"
for _ in $(seq 50); do curl -sf -o /dev/null "http://127.0.0.1:$NGINX_PORT/cylinder.dms" && break; sleep 0.1; done
echo "range part alone: wrk -t2 -c$CONNS -d${RANGE_SECS}s, one chunk range per request (mean $(jq '[.chunks[].length] | add / length | floor' "$WORK/manifest.json") bytes)"
for round in 1 2; do
    for s in dms-server nginx; do
        if [ "$s" = nginx ]; then url="http://127.0.0.1:$NGINX_PORT"; path=/cylinder.dms; else url=$BASE; path=/v1/sequences/cylinder/stream; fi
        timeout $((RANGE_SECS + 30)) wrk -t2 -c"$CONNS" -d"${RANGE_SECS}s" --latency -s "$WORK/ranges.lua" "$url" -- "$path" > "$WORK/r.txt" 2>&1 || true
        printf '  round %s %-10s %9s req/s  p99 %8s  %s\n' "$round" "$s" "$(awk '/^Requests\/sec:/ {print $2}' "$WORK/r.txt")" \
            "$(awk '$1 == "99%" {print $2}' "$WORK/r.txt")" "$(grep -E 'Non-2xx|Socket errors' "$WORK/r.txt" | tr '\n' ' ')"
    done
done
sample final
[ "$UNEXPECTED" = 0 ]
