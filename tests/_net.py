"""What a process listens on, for the tests that check servers bind 127.0.0.1 only (Linux /proc)."""
from __future__ import annotations

import os
import socket


def listening_addresses(pid: int) -> list[str]:
    """The local addresses ("ip:port") the TCP sockets of process ``pid`` listen on (from /proc)."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    out = []
    for table, family in (("/proc/net/tcp", socket.AF_INET), ("/proc/net/tcp6", socket.AF_INET6)):
        if not os.path.exists(table):
            continue
        for line in open(table).read().splitlines()[1:]:
            f = line.split()
            if f[3] != "0A" or f[9] not in inodes:  # 0A = LISTEN
                continue
            ip_hex, port = f[1].split(":")
            raw = bytes.fromhex(ip_hex)
            raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))  # /proc prints 32-bit words host-endian
            out.append(f"{socket.inet_ntop(family, raw)}:{int(port, 16)}")
    return out
