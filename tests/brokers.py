"""Real mosquitto brokers for the tests: plain, with passwords, with TLS and an ACL file.

Certificates are made in the test with `cryptography` (a CA, a server certificate for
127.0.0.1/localhost, a client certificate, and a second CA that signed none of them).
"""

from __future__ import annotations

import datetime as dt
import getpass
import shutil
import socket
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest


@dataclass
class Broker:
    host: str
    port: int
    username: str | None = None
    password: str | None = None
    proc: subprocess.Popen[bytes] | None = None
    conf: Path | None = None
    certs: dict[str, Path] = field(default_factory=dict)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            self.proc.wait(5)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def make_certs(folder: Path) -> dict[str, Path]:
    """ca, server, client (cert + key each) and an unrelated wrong_ca, as PEM files."""
    import ipaddress

    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    now = dt.datetime.now(dt.UTC)

    def name(cn: str) -> x509.Name:
        return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])

    def cert(
        cn: str,
        key: ec.EllipticCurvePrivateKey,
        issuer: tuple[x509.Name, ec.EllipticCurvePrivateKey] | None,
        ca: bool,
        usage: list[x509.ObjectIdentifier] | None = None,
        san: bool = False,
    ) -> x509.Certificate:
        iss_name, iss_key = issuer if issuer else (name(cn), key)
        b = (
            x509.CertificateBuilder()
            .subject_name(name(cn))
            .issuer_name(iss_name)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(minutes=5))
            .not_valid_after(now + dt.timedelta(days=2))
            .add_extension(x509.BasicConstraints(ca=ca, path_length=None), critical=True)
        )
        if usage:
            b = b.add_extension(x509.ExtendedKeyUsage(usage), critical=False)
        if san:
            b = b.add_extension(
                x509.SubjectAlternativeName(
                    [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]
                ),
                critical=False,
            )
        return b.sign(iss_key, hashes.SHA256())

    def write(stem: str, c: x509.Certificate, k: ec.EllipticCurvePrivateKey) -> None:
        (folder / f"{stem}.crt").write_bytes(c.public_bytes(serialization.Encoding.PEM))
        kp = folder / f"{stem}.key"
        kp.write_bytes(
            k.private_bytes(
                serialization.Encoding.PEM,
                serialization.PrivateFormat.PKCS8,
                serialization.NoEncryption(),
            )
        )
        kp.chmod(0o600)

    folder.mkdir(parents=True, exist_ok=True)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca = cert("safenav test CA", ca_key, None, ca=True)
    write("ca", ca, ca_key)
    wrong_key = ec.generate_private_key(ec.SECP256R1())
    write("wrong_ca", cert("someone else's CA", wrong_key, None, ca=True), wrong_key)
    for stem, usage, san in (
        ("server", ExtendedKeyUsageOID.SERVER_AUTH, True),
        ("client", ExtendedKeyUsageOID.CLIENT_AUTH, False),
    ):
        k = ec.generate_private_key(ec.SECP256R1())
        write(stem, cert(stem, k, (ca.subject, ca_key), ca=False, usage=[usage], san=san), k)
    return {p.stem + p.suffix.replace(".", "_"): p for p in folder.iterdir()}


def start(
    tmp: Path,
    auth: bool = True,
    tls: bool = False,
    require_cert: bool = False,
    acl_file: Path | None = None,
    users: dict[str, str] | None = None,
) -> Broker:
    """A mosquitto on a free port; `tls` serves only TLS there (certificates in `certs`)."""
    exe = shutil.which("mosquitto") or "/usr/sbin/mosquitto"
    if not Path(exe).exists():
        pytest.fail("mosquitto is not installed (.ci/run installs it with apt-get)")
    tmp.mkdir(parents=True, exist_ok=True)
    port = free_port()
    # as root, mosquitto drops to user "mosquitto", who cannot read the test's files
    conf = [f"listener {port} 127.0.0.1", "persistence false", f"user {getpass.getuser()}"]
    broker = Broker("127.0.0.1", port)
    if tls:
        broker.certs = make_certs(tmp / "certs")
        c = broker.certs
        conf += [f"cafile {c['ca_crt']}", f"certfile {c['server_crt']}"]
        conf += [f"keyfile {c['server_key']}", "tls_version tlsv1.2"]
        conf += [f"require_certificate {'true' if require_cert else 'false'}"]
    accounts = dict(users or {})
    if auth and not accounts:
        accounts = {"pilot": "s3cret"}
    if accounts:
        pw = tmp / "passwd"
        pw.unlink(missing_ok=True)
        tool = shutil.which("mosquitto_passwd") or "mosquitto_passwd"
        for k, (user, secret) in enumerate(accounts.items()):
            args = [tool, "-b"] + (["-c"] if k == 0 else []) + [str(pw), user, secret]
            subprocess.run(args, check=True)
        pw.chmod(0o600)
        conf += ["allow_anonymous false", f"password_file {pw}"]
        broker.username, broker.password = next(iter(accounts.items()))
    else:
        conf += ["allow_anonymous true"]
    if acl_file is not None:
        conf += [f"acl_file {acl_file}"]
    cf = tmp / f"mosquitto-{port}.conf"
    cf.write_text("\n".join(conf) + "\n")
    broker.conf = cf
    broker.proc = subprocess.Popen(
        [exe, "-c", str(cf)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    t_end = time.monotonic() + 10
    while time.monotonic() < t_end:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return broker
        except OSError:
            time.sleep(0.05)
    broker.proc.kill()
    pytest.fail("mosquitto did not start")
