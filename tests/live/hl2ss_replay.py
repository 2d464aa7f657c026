"""A small hl2ss spatial-input server for the tests: serves a recorded ``.bin`` file's
packets to the first client, paced by their timestamps, then closes.

    python hl2ss_replay.py FILE [--speed S]   (prints the port it listens on, then serves)

It reads the recording on its own (header: 8-byte magic, u16 port, u32 user-data length,
user data; then u64 ticks, u32 size, payload), as a peer would, without hgcli.
"""

from __future__ import annotations

import socket
import struct
import sys
import time


def main() -> None:
    path = sys.argv[1]
    speed = float(sys.argv[3]) if len(sys.argv) > 3 and sys.argv[2] == "--speed" else 1.0
    data = open(path, "rb").read()  # noqa: PTH123, SIM115 (a peer script, kept plain)
    _magic, _port, user = struct.unpack_from("<8sHI", data)
    at = 14 + user
    packets = []
    while at < len(data):
        ticks, size = struct.unpack_from("<QI", data, at)
        packets.append((ticks, data[at:at + 12 + size]))
        at += 12 + size
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    print(server.getsockname()[1], flush=True)
    conn, _ = server.accept()
    start = time.perf_counter()
    for ticks, raw in packets:
        due = start + (ticks - packets[0][0]) * 1e-7 / speed
        time.sleep(max(0.0, due - time.perf_counter()))
        conn.sendall(raw)
    conn.close()
    server.close()


if __name__ == "__main__":
    main()
