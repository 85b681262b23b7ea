"""A run's credentials: who may join its zenoh sessions, and who may speak on each key.

Two independent layers, both made fresh by the launcher for every run and handed to its
nodes through the run's private directory (mode 0700, files 0600), never on a command
line or in a world-readable file:

- `zenoh-users`: one user name (the node's) and a random password per node, in zenoh's
  user/password dictionary format. Every session of the run presents its own and accepts
  only the run's (zenoh's `transport.auth.usrpwd`, on unix sockets and TCP alike), so a
  process without them cannot connect, let alone subscribe or publish.
- `secret`: 32 random bytes from which each node's message key is derived. Every message
  carries a tag, keyed BLAKE2b of its bytes with the key of the task that owns its key
  expression (rt_target.transport.wire), and a receiver drops and counts a message whose tag does
  not verify: a key accepts messages from the task that owns it only, even from a process
  that got hold of the transport's passwords.
"""

from __future__ import annotations

import hashlib
import os
import secrets
from dataclasses import dataclass
from pathlib import Path

SECRET_FILE = "secret"
USERS_FILE = "zenoh-users"
SECRET_BYTES = 32


def node_key(secret: bytes, node: str) -> bytes:
    """The message key of `node`, derived from the run's secret."""
    return hashlib.blake2b(node.encode(), key=secret, digest_size=32, person=b"rt-target-key").digest()


def _write_private(path: Path, data: bytes) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


def create(private_dir: str | Path, nodes) -> None:
    """Make the run's secret and every node's zenoh password in `private_dir`."""
    private_dir = Path(private_dir)
    _write_private(private_dir / SECRET_FILE, secrets.token_bytes(SECRET_BYTES))
    lines = "".join(f"{node}:{secrets.token_hex(16)}\n" for node in nodes)
    _write_private(private_dir / USERS_FILE, lines.encode())


@dataclass(frozen=True)
class Credentials:
    """What one process of a run knows: the secret, and the zenoh users of the run."""

    secret: bytes
    users_file: Path
    passwords: dict[str, str]

    @classmethod
    def load(cls, private_dir: str | Path) -> "Credentials":
        private_dir = Path(private_dir)
        secret = (private_dir / SECRET_FILE).read_bytes()
        users = private_dir / USERS_FILE
        passwords = dict(line.split(":", 1) for line in users.read_text().split())
        return cls(secret, users, passwords)

    def key(self, node: str) -> bytes:
        return node_key(self.secret, node)

    def zenoh_auth(self, node: str) -> dict:
        """zenoh's `transport.auth` section for a session that joins as `node`."""
        if node not in self.passwords:
            raise KeyError(f"{node!r} is not a user of this run ({', '.join(sorted(self.passwords))})")
        return {"usrpwd": {"user": node, "password": self.passwords[node], "dictionary_file": str(self.users_file)}}
