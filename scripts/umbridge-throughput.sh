#!/usr/bin/env bash
# Requests per second of `pisces serve` on a cheap model: the `posterior` of the line problem
# (tests/data/line.toml, six outputs; an evaluation takes well under a microsecond), so the
# figure is the server's and the client's overhead per request. Clients: the `umbridge`
# Python package (`HTTPModel`, a new connection per request, as the package does) and a
# plain keep-alive HTTP connection per client thread, from 1 and several client threads.
# Prints one line per case; docs/umbridge.md quotes the numbers. Needs the virtual
# environment of scripts/install-umbridge.sh. Not a test: timings depend on the machine.
#
#   scripts/umbridge-throughput.sh [REQUESTS] [SERVER_THREADS]    (defaults 2000, 2)
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
requests="${1:-2000}"
server_threads="${2:-2}"
py=target/umbridge-venv/bin/python
if [ ! -x "$py" ]; then
    echo "umbridge-throughput: $py is missing: run scripts/install-umbridge.sh" >&2
    exit 2
fi
cargo build --release --quiet --bin pisces
bin="${CARGO_TARGET_DIR:-target}/release/pisces"
log="$(mktemp)"
"$bin" serve tests/data/line.toml --port 0 --threads "$server_threads" 2>"$log" &
pid=$!
trap 'kill "$pid" 2>/dev/null || true; wait "$pid" 2>/dev/null || true; rm -f "$log"' EXIT
for _ in $(seq 300); do
    grep -q '^pisces serve: serving' "$log" && break
    kill -0 "$pid" 2>/dev/null || { cat "$log" >&2; exit 1; }
    sleep 0.1
done
url="$(sed -n 's/^pisces serve: serving .* on \(http:[^ ]*\)$/\1/p' "$log")"
[ -n "$url" ] || { echo "umbridge-throughput: no ready line from pisces serve" >&2; cat "$log" >&2; exit 1; }
echo "pisces serve --threads $server_threads on $url; $requests requests per case; $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg)"
"$py" - "$url" "$requests" <<'EOF'
import http.client, json, sys, time, urllib.parse
from concurrent.futures import ThreadPoolExecutor
import umbridge

url, total = sys.argv[1], int(sys.argv[2])
host = urllib.parse.urlparse(url)
point = [0.1, 0.9]
model = umbridge.HTTPModel(url, "posterior")
expected = model([point])[0][0]

def with_umbridge(n):
    for _ in range(n):
        assert model([point])[0][0] == expected

def with_keep_alive(n):
    c = http.client.HTTPConnection(host.hostname, host.port)
    body = json.dumps({"name": "posterior", "input": [point], "config": {}})
    for _ in range(n):
        c.request("POST", "/Evaluate", body, {"Content-Type": "application/json"})
        r = c.getresponse()
        assert json.loads(r.read())["output"][0][0] == expected
    c.close()

for name, client in [("umbridge.HTTPModel", with_umbridge), ("keep-alive http.client", with_keep_alive)]:
    for threads in [1, 2, 4]:
        each = total // threads
        start = time.perf_counter()
        with ThreadPoolExecutor(threads) as pool:
            list(pool.map(client, [each] * threads))
        seconds = time.perf_counter() - start
        n = each * threads
        print(f"{name:24s} {threads} client thread(s): {n / seconds:8.0f} requests/s ({1e3 * seconds / n:.3f} ms each)")
EOF
