"""How a launcher proves itself to an agent, and the agent to it: a key both hold, which
never crosses the wire.

The key is 32 random bytes in a file both hosts hold (`rt-target agent-key`; hex, mode
0600). Every message between a launcher and an agent is sealed: `MAGIC`, an 8-byte
sequence number, HMAC-SHA256 over what the message is for, the sequence number and the
body, then the body. Without a key (over mutual TLS, whose certificates authenticate the
link) the MAC is zeros and nobody checks it.

- `hello` carries the launcher's nonce, and the agent's answer is sealed over it: only an
  agent with the key answers it. The answer carries a fresh challenge.
- `launch` is sealed over that challenge, which the agent takes back: a launch counts once,
  and a recorded one never again.
- Every later message of the run, both ways, is sealed with the run's own key (from the
  key, the challenge and the run id) and numbered; a receiver takes each number once
  (`SequenceWindow`), so a replayed request or status is dropped. A reply is sealed over
  the number of its request.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import re
import secrets
from pathlib import Path

MAGIC = b"rta1"
KEY_BYTES = 32
MAC_BYTES = 32
NONCE_HEX = 32  # the length of a nonce or challenge, in hex characters
HEADER_BYTES = len(MAGIC) + 8 + MAC_BYTES


class AgentAuthError(ValueError):
    """A message that is not sealed as it must be, or a key file that cannot be used (one line)."""


def write_agent_key(path: str | Path) -> Path:
    """A new key in `path` (hex, 0600); an existing file is never overwritten."""
    path = Path(path)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise AgentAuthError(f"{path}: exists; a key is never overwritten (remove it first, or use it)") from None
    with os.fdopen(fd, "w") as f:
        f.write(secrets.token_hex(KEY_BYTES) + "\n")
    return path


def load_agent_key(path: str | Path) -> bytes:
    path = Path(path)
    try:
        mode = path.stat().st_mode
        text = path.read_text().strip()
    except OSError as exc:
        raise AgentAuthError(f"{path}: cannot read the agent key ({exc.strerror or exc})") from None
    if mode & 0o077:
        raise AgentAuthError(f"{path}: readable by others (mode {mode & 0o777:o}); chmod 600 it")
    if not re.fullmatch(f"[0-9a-f]{{{2 * KEY_BYTES}}}", text):
        raise AgentAuthError(f"{path}: not an agent key ({2 * KEY_BYTES} hex digits; `rt-target agent-key` makes one)")
    return bytes.fromhex(text)


def nonce() -> str:
    return secrets.token_hex(NONCE_HEX // 2)


def run_key(key: bytes | None, challenge: str, run_id: str) -> bytes | None:
    """The key of one run's messages, from the agent key and that run's launch."""
    if key is None:
        return None
    return hmac.new(key, b"run\0" + challenge.encode() + b"\0" + run_id.encode(), hashlib.sha256).digest()


def _mac(key: bytes | None, purpose: str, seq: bytes, body: bytes) -> bytes:
    if key is None:
        return bytes(MAC_BYTES)
    return hmac.new(key, purpose.encode() + b"\0" + seq + body, hashlib.sha256).digest()


def seal(key: bytes | None, purpose: str, seq: int, body: bytes) -> bytes:
    number = seq.to_bytes(8, "big")
    return MAGIC + number + _mac(key, purpose, number, body) + body


def unseal(key: bytes | None, purpose: str, data: bytes) -> tuple[int, bytes]:
    """(sequence number, body) of a sealed message; AgentAuthError if it is not sealed for
    `purpose` with `key` (with no key, only its form is checked)."""
    if len(data) < HEADER_BYTES or not data.startswith(MAGIC):
        raise AgentAuthError("not a sealed message")
    number, mac = data[len(MAGIC) : len(MAGIC) + 8], data[len(MAGIC) + 8 : HEADER_BYTES]
    body = data[HEADER_BYTES:]
    if key is not None and not hmac.compare_digest(mac, _mac(key, purpose, number, body)):
        raise AgentAuthError(f"{purpose.split(' ')[0]}: not sealed with this key")
    return int.from_bytes(number, "big"), body


class SequenceWindow:
    """Takes each sequence number once, in any order within the last `size`."""

    def __init__(self, size: int = 4096):
        self.size = size
        self.highest = 0
        self._seen: set[int] = set()

    def take(self, seq: int) -> bool:
        if seq in self._seen or seq <= self.highest - self.size:
            return False
        self._seen.add(seq)
        if seq > self.highest:
            self.highest = seq
            if len(self._seen) > 2 * self.size:
                self._seen = {s for s in self._seen if s > self.highest - self.size}
        return True
