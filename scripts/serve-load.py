#!/usr/bin/env python3
"""Load test of `lodestar serve`: p50/p99 latency and throughput at 1, 2 and 8 concurrent clients.

Each client sends plan queries (the queries file: one JSON request per line) one after another
on loopback; a level stops after --requests answers or --seconds, whichever comes first, so the
loop is bounded in count and time. Prints one Markdown row per concurrency level.

usage: scripts/serve-load.py --url http://127.0.0.1:PORT --queries FILE [--requests 200]
       [--seconds 20] [--levels 1,2,8]
"""

import argparse
import json
import statistics
import sys
import threading
import time
import urllib.error
import urllib.parse
import urllib.request


def post(url, body):
    req = urllib.request.Request(url + "/v1/plan", data=body, headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(req, timeout=60) as r:
        return r.status, json.loads(r.read())


def level(url, queries, clients, requests, seconds):
    latencies, failures, lock = [], [0], threading.Lock()
    deadline = time.monotonic() + seconds
    counter = [0]

    def client(k):
        while time.monotonic() < deadline:
            with lock:
                if counter[0] >= requests:
                    return
                i = counter[0]
                counter[0] += 1
            body = queries[(i + k) % len(queries)]
            t = time.perf_counter()
            try:
                status, doc = post(url, body)
                ok = status == 200 and doc.get("found")
            except (urllib.error.URLError, OSError):
                ok = False
            dt = time.perf_counter() - t
            with lock:
                if ok:
                    latencies.append(dt)
                else:
                    failures[0] += 1

    started = time.perf_counter()
    threads = [threading.Thread(target=client, args=(k,)) for k in range(clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall = time.perf_counter() - started
    latencies.sort()
    p = lambda q: 1e3 * latencies[min(len(latencies) - 1, int(q * len(latencies)))] if latencies else float("nan")
    return len(latencies), failures[0], p(0.5), p(0.99), len(latencies) / wall


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--url", required=True)
    ap.add_argument("--queries", required=True)
    ap.add_argument("--requests", type=int, default=200)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--levels", default="1,2,8")
    a = ap.parse_args()
    host = urllib.parse.urlparse(a.url).hostname
    if host not in ("127.0.0.1", "localhost", "::1"):
        sys.exit(f"--url {a.url}: the load test runs on loopback only")
    with open(a.queries) as f:
        queries = [line.strip().encode() for line in f if line.strip()]
    if not queries:
        sys.exit(f"{a.queries}: no queries")
    print("| clients | answered | failed | p50 ms | p99 ms | queries/s |")
    print("|---|---|---|---|---|---|")
    bad = 0
    for clients in (int(c) for c in a.levels.split(",")):
        n, failed, p50, p99, qps = level(a.url, queries, clients, a.requests, a.seconds)
        bad += failed
        print(f"| {clients} | {n} | {failed} | {p50:.2f} | {p99:.2f} | {qps:.1f} |", flush=True)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
