"""A raw RTDE client that counts every data package arriving at its socket.

Speaks RTDE protocol 2 itself (no client library between the socket and
the count): requests the protocol version, sets up one output recipe at
500 Hz, starts, and counts the data packages ('U') that arrive over
--seconds, after the first. Prints one JSON line: packages, seconds,
rate_hz, and the largest gap between two packages.

    python3 benches/peers/ur/rtde_rate.py --host 127.0.0.1 --seconds 10
"""

import argparse
import json
import socket
import struct
import time


def read_exact(s, n):
    buf = bytearray()
    while len(buf) < n:
        chunk = s.recv(n - len(buf))
        if not chunk:
            raise ConnectionError("the controller closed the connection")
        buf += chunk
    return bytes(buf)


def read_package(s):
    size, kind = struct.unpack(">HB", read_exact(s, 3))
    return kind, read_exact(s, size - 3)


def send_package(s, kind, payload=b""):
    s.sendall(struct.pack(">HB", len(payload) + 3, kind) + payload)


def expect(s, kind):
    while True:
        k, payload = read_package(s)
        if k == kind:
            return payload
        if k != ord("M"):  # text messages may come first
            raise RuntimeError(f"expected {chr(kind)!r}, got {chr(k)!r}")


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=30004)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--frequency", type=float, default=500.0)
    a = p.parse_args()
    s = socket.create_connection((a.host, a.port))
    s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    send_package(s, ord("V"), struct.pack(">H", 2))
    assert expect(s, ord("V")) == b"\x01", "protocol 2 refused"
    send_package(s, ord("O"), struct.pack(">d", a.frequency) + b"timestamp,actual_q")
    reply = expect(s, ord("O"))
    assert reply[0] != 0, f"output recipe refused: {reply[1:]!r}"
    send_package(s, ord("S"))
    assert expect(s, ord("S")) == b"\x01", "start refused"
    expect(s, ord("U"))
    start = last = time.monotonic()
    count, gap = 0, 0.0
    while True:
        k, _ = read_package(s)
        now = time.monotonic()
        if now - start >= a.seconds:
            break
        if k == ord("U"):
            count += 1
            gap = max(gap, now - last)
            last = now
    elapsed = now - start
    send_package(s, ord("P"))
    s.close()
    print(json.dumps({
        "packages": count,
        "seconds": round(elapsed, 4),
        "rate_hz": round(count / elapsed, 2),
        "max_gap_ms": round(gap * 1e3, 2),
    }))


if __name__ == "__main__":
    main()
