"""HTTPS for the headset page: WebXR runs only in a secure context, and a headset reaches
hgcli by its LAN address, so ``hgcli live`` serves with a self-signed certificate.

It is made once (by Debian's ``openssl``) and kept in the user's config folder
(``$XDG_CONFIG_HOME/hgcli``, else ``~/.config/hgcli``), so a headset accepts it once; it
is made again only when the address the page is served on is not among its names (the
headset then asks again). docs/live.md says how to accept it on each headset.
"""

from __future__ import annotations

import ipaddress
import os
import shutil
import socket
import ssl
import subprocess
import tempfile
from pathlib import Path

from hgcli.errors import GuidanceError

CERT = "live-cert.pem"
KEY = "live-key.pem"
NAMES = "live-cert.names"


def config_dir() -> Path:
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "hgcli"


def lan_address() -> str:
    """This machine's address on its default route (no packet is sent), else 127.0.0.1."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect(("10.254.254.254", 1))
            return str(s.getsockname()[0])
        except OSError:
            return "127.0.0.1"


def _san(names: list[str]) -> str:
    out = []
    for name in names:
        try:
            ipaddress.ip_address(name)
            out.append(f"IP:{name}")
        except ValueError:
            out.append(f"DNS:{name}")
    return ",".join(out)


def certificate(host: str, folder: Path | None = None) -> tuple[Path, Path]:
    """The certificate and key for serving on ``host`` (made if missing or if ``host`` is
    not among its names)."""
    d = folder or config_dir()
    cert, key, names_file = d / CERT, d / KEY, d / NAMES
    names = sorted({host, "localhost", "127.0.0.1"})
    if cert.is_file() and key.is_file() and names_file.is_file():
        known = names_file.read_text().split()
        if host in known:
            return cert, key
        names = sorted(set(known) | set(names))
    if shutil.which("openssl") is None:
        raise GuidanceError("making the page's HTTPS certificate needs openssl",
                            hint="install it (apt-get install openssl), or serve plain HTTP "
                                 "to a browser on this machine with --http")
    d.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=d) as tmp:
        t_cert, t_key = Path(tmp) / CERT, Path(tmp) / KEY
        proc = subprocess.run(
            ["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-sha256",
             "-days", "825", "-subj", "/CN=hgcli live", "-keyout", str(t_key),
             "-out", str(t_cert), "-addext", f"subjectAltName={_san(names)}"],
            capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            raise GuidanceError(f"openssl could not make the page's certificate: "
                                f"{proc.stderr.strip().splitlines()[-1:]}")
        t_key.chmod(0o600)
        t_key.replace(key)
        t_cert.replace(cert)
    names_file.write_text("\n".join(names) + "\n")
    return cert, key


def server_context(host: str, folder: Path | None = None) -> ssl.SSLContext:
    cert, key = certificate(host, folder)
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    ctx.load_cert_chain(cert, key)
    return ctx
