"""TLS for links off the host: a small certificate authority per run, and mutual
authentication.

Off loopback, a run's zenoh links are TLS, and both ends show a certificate of the run's
own CA (zenoh's mTLS). The launcher's host makes the CA and one key and certificate per
node (`make_run_ca`), with openssl: EC P-256, valid for a day, each certificate naming the
node's addresses. A peer without a certificate of this CA cannot complete the handshake,
so it can neither subscribe nor publish. The per-run user/password and the message tags
(rt_target.transport.credentials, rt_target.transport.wire) still apply on top.

`link_policy` refuses a plan that would listen or connect off loopback in the clear,
unless the scenario says `insecure = true`, and then it warns.
"""

from __future__ import annotations

import ipaddress
import os
import shutil
import ssl
import subprocess
from pathlib import Path

LOOPBACK_PROTOCOLS = ("unixsock-stream",)
DAYS = 1  # a run's certificates outlive the run by a day at most


class TlsError(RuntimeError):
    """The certificates could not be made (one line: what failed)."""


def _openssl(*args: str, cwd: Path) -> None:
    exe = shutil.which("openssl")
    if exe is None:
        raise TlsError("making TLS certificates needs openssl, which is not installed")
    proc = subprocess.run([exe, *args], cwd=cwd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise TlsError(f"openssl {args[0]} failed: {proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else proc.returncode}")


def make_run_ca(directory: str | Path, nodes: dict[str, list[str]]) -> Path:
    """A CA and, for each node, a key and certificate for the addresses (IPs or names) it
    listens on; everything in `directory` (0700, keys 0600). Returns the directory."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    os.chmod(d, 0o700)
    _openssl("ecparam", "-name", "prime256v1", "-genkey", "-noout", "-out", "ca.key", cwd=d)
    _openssl("req", "-x509", "-new", "-key", "ca.key", "-sha256", "-days", str(DAYS), "-subj", "/CN=rt-target run CA",
             "-addext", "basicConstraints=critical,CA:TRUE", "-addext", "keyUsage=critical,keyCertSign,cRLSign",
             "-out", "ca.pem", cwd=d)  # fmt: skip
    for node, addresses in nodes.items():
        names = []
        for a in addresses or ["127.0.0.1"]:
            try:
                ipaddress.ip_address(a)
                names.append(f"IP:{a}")
            except ValueError:
                names.append(f"DNS:{a}")
        (d / f"{node}.ext").write_text(
            "basicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\n"
            f"extendedKeyUsage=serverAuth,clientAuth\nsubjectAltName={','.join(names)}\n"
        )
        _openssl("ecparam", "-name", "prime256v1", "-genkey", "-noout", "-out", f"{node}.key", cwd=d)
        _openssl("req", "-new", "-key", f"{node}.key", "-subj", f"/CN={node}", "-out", f"{node}.csr", cwd=d)
        _openssl("x509", "-req", "-in", f"{node}.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial",
                 "-days", str(DAYS), "-sha256", "-extfile", f"{node}.ext", "-out", f"{node}.pem", cwd=d)  # fmt: skip
        (d / f"{node}.csr").unlink()
        (d / f"{node}.ext").unlink()
    for key in d.glob("*.key"):
        os.chmod(key, 0o600)
    return d


def tls_section(directory: str | Path, node: str) -> dict:
    """zenoh's transport.link.tls for `node`: its certificate both ways, the run's CA as the
    only root, the peer's certificate required (mTLS)."""
    d = Path(directory)
    cert, key, ca = d / f"{node}.pem", d / f"{node}.key", d / "ca.pem"
    for path in (cert, key, ca):
        if not path.is_file():
            raise TlsError(f"{path}: missing; make the certificates with `rt-target certs {node}=ADDRESS ...` (one "
                           f"NAME=ADDRESS per host) and copy ca.pem, {node}.pem and {node}.key into {d}")  # fmt: skip
    return {
        "root_ca_certificate": str(ca),
        "listen_certificate": str(cert),
        "listen_private_key": str(key),
        "connect_certificate": str(cert),
        "connect_private_key": str(key),
        "enable_mtls": True,
        "verify_name_on_connect": True,
    }


def server_context(directory: str | Path, node: str) -> ssl.SSLContext:
    """The same mutual TLS as `tls_section`'s listener, for a listener of our own
    (rt_target.transport.guard): `node`'s certificate, TLS 1.3, and a peer certificate of
    the run's CA required."""
    d = Path(directory)
    cert, key, ca = d / f"{node}.pem", d / f"{node}.key", d / "ca.pem"
    for path in (cert, key, ca):
        if not path.is_file():
            raise TlsError(f"{path}: missing; make the run's certificates first (make_run_ca)")
    context = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    context.minimum_version = ssl.TLSVersion.TLSv1_3
    context.verify_mode = ssl.CERT_REQUIRED
    try:
        context.load_cert_chain(cert, key)
        context.load_verify_locations(cafile=str(ca))
    except (ssl.SSLError, OSError) as exc:
        raise TlsError(f"{d}: the certificates of {node} do not load ({exc})") from None
    return context


def off_loopback(locator: str) -> bool:
    """Whether a zenoh locator reaches past this host (a unix socket or 127.x never does)."""
    protocol, _, address = locator.partition("/")
    if protocol in LOOPBACK_PROTOCOLS:
        return False
    host = address.rsplit(":", 1)[0].strip("[]")
    try:
        return not ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host != "localhost"


def link_policy(locators: list[str], insecure: bool = False) -> str | None:
    """None when the links may be opened as planned; else the one-line refusal. A link off
    loopback must be `tls/` (or `quic/`, TLS inside), unless `insecure` (then the caller
    warns: see `insecure_warning`)."""
    clear = in_the_clear(locators)
    if clear and not insecure:
        return (f"{clear[0]}: a link off this host must be TLS (tls/ADDRESS:PORT with the run's certificates); "
                "set insecure = true to allow it in the clear")  # fmt: skip
    return None


def in_the_clear(locators: list[str]) -> list[str]:
    """The locators that leave the host without TLS."""
    return [loc for loc in locators if off_loopback(loc) and not loc.startswith(("tls/", "quic/"))]


def insecure_warning(locators: list[str]) -> str | None:
    clear = in_the_clear(locators)
    return f"warning: {', '.join(clear)} in the clear (insecure = true): anyone on that network can read the run" if clear else None
