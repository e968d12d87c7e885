"""A lab's TLS certificates (`assist certs`, docs/security.md): its own certificate authority,
a router's certificate for the names and addresses it is reached by, and clients'
certificates, made with `cryptography`. Keys are ECDSA P-256, written at mode 0600; the
certificates last LIFETIME_DAYS. A client trusts the router because the lab's CA signed its
certificate (`--tls DIR` on any command: services/bus.py).
"""

from __future__ import annotations

import datetime
import ipaddress
import os
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

LIFETIME_DAYS = 825  # what browsers and most TLS stacks accept for a leaf at most
CA_NAME = "assist lab CA"
CA_CERT, CA_KEY = "ca.pem", "ca.key"
ROUTER = "router"
PAGES = "pages"  # the browser pages' server (assist ui --https)


def _name(common: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common)])


def _write_key(path: Path, key) -> None:
    data = key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )
    descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(descriptor, "wb") as out:
        out.write(data)


def _write_cert(path: Path, cert: x509.Certificate) -> None:
    path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def _window() -> tuple[datetime.datetime, datetime.datetime]:
    now = datetime.datetime.now(datetime.UTC)
    return now - datetime.timedelta(minutes=5), now + datetime.timedelta(days=LIFETIME_DAYS)


def authority(folder: Path) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey, bool]:
    """The lab's CA in `folder`: read if there, else made; (certificate, key, made now)."""
    cert_path, key_path = folder / CA_CERT, folder / CA_KEY
    if cert_path.exists() and key_path.exists():
        cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
        key = serialization.load_pem_private_key(key_path.read_bytes(), password=None)
        return cert, key, False
    folder.mkdir(parents=True, exist_ok=True)
    key = ec.generate_private_key(ec.SECP256R1())
    start, end = _window()
    usage = x509.KeyUsage(
        digital_signature=True,
        key_cert_sign=True,
        crl_sign=True,
        content_commitment=False,
        key_encipherment=False,
        data_encipherment=False,
        key_agreement=False,
        encipher_only=False,
        decipher_only=False,
    )
    cert = (
        x509.CertificateBuilder()
        .subject_name(_name(CA_NAME))
        .issuer_name(_name(CA_NAME))
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(end)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(usage, critical=True)
        .sign(key, hashes.SHA256())
    )
    _write_key(key_path, key)
    _write_cert(cert_path, cert)
    return cert, key, True


def issue(folder: Path, name: str, hosts: list[str]) -> tuple[Path, Path]:
    """A certificate signed by the lab's CA for `name`, valid for `hosts` (DNS names or IP
    addresses; a client's may have none), as `name`.pem and `name`.key in `folder`."""
    ca_cert, ca_key, _ = authority(folder)
    key = ec.generate_private_key(ec.SECP256R1())
    start, end = _window()
    builder = (
        x509.CertificateBuilder()
        .subject_name(_name(name))
        .issuer_name(ca_cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(end)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(
            x509.ExtendedKeyUsage(
                [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
            ),
            critical=False,
        )
    )
    if hosts:
        builder = builder.add_extension(
            x509.SubjectAlternativeName([_host(h) for h in hosts]), critical=False
        )
    cert = builder.sign(ca_key, hashes.SHA256())
    cert_path, key_path = folder / f"{name}.pem", folder / f"{name}.key"
    _write_key(key_path, key)
    _write_cert(cert_path, cert)
    return cert_path, key_path


def _host(host: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(host))
    except ValueError:
        return x509.DNSName(host)


def tls_link(folder: Path, router: bool) -> dict:
    """Zenoh's `transport/link/tls` for a router (its certificate and key) or a client (the
    lab's CA to check the router by), from `assist certs`' folder."""
    if router:
        cert, key = folder / f"{ROUTER}.pem", folder / f"{ROUTER}.key"
        if not (cert.exists() and key.exists()):
            raise FileNotFoundError(f"{folder}: no router certificate (assist certs --host ...)")
        return {"listen_certificate": str(cert.resolve()), "listen_private_key": str(key.resolve())}
    ca = folder / CA_CERT
    if not ca.exists():
        raise FileNotFoundError(f"{folder}: no {CA_CERT} (assist certs makes the lab's CA)")
    return {"root_ca_certificate": str(ca.resolve())}


def pages_tls(folder: Path):
    """An ssl.SSLContext for the pages' server (HTTPS, and WSS for their websocket) from
    `assist certs --pages`' certificate in `folder`."""
    import ssl

    cert, key = folder / f"{PAGES}.pem", folder / f"{PAGES}.key"
    if not (cert.exists() and key.exists()):
        raise FileNotFoundError(f"{folder}: no pages certificate (assist certs --pages HOST)")
    context = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    context.minimum_version = ssl.TLSVersion.TLSv1_2
    context.load_cert_chain(cert, key)
    return context
