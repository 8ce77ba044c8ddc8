"""A self-signed certificate for serving the VR page to a headset on the network.

A headset's browser allows WebXR only in a secure context: ``http://localhost`` is one, a LAN
address over plain HTTP is not. The certificate is made on first use, names ``localhost``,
this machine's name and its LAN addresses, and lives in the user's config folder; it is made
anew when the machine has an address it does not name (another network).
"""

from __future__ import annotations

import datetime
import ipaddress
import socket
from pathlib import Path

CERT_NAME = "vr-cert.pem"
KEY_NAME = "vr-key.pem"
VALID_DAYS = 825          # the longest validity browsers accept for a server certificate


def lan_addresses() -> list[str]:
    """This machine's IPv4 addresses other than loopback (best effort, no traffic sent)."""
    found: set[str] = set()
    try:
        found.update(str(info[4][0]) for info in socket.getaddrinfo(socket.gethostname(), None, socket.AF_INET))
    except OSError:
        pass
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.connect(("10.255.255.255", 1))     # UDP connect picks the outgoing interface, sends nothing
        found.add(probe.getsockname()[0])
    except OSError:
        pass
    finally:
        probe.close()
    return sorted(a for a in found if not ipaddress.ip_address(a).is_loopback)


def certificate_names(cert_path: Path) -> set[str]:
    """The DNS names and IP addresses a certificate file is valid for."""
    from cryptography import x509

    cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
    san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    names = set(san.get_values_for_type(x509.DNSName))
    names.update(str(a) for a in san.get_values_for_type(x509.IPAddress))
    return names


def ensure_certificate(folder: Path, addresses: list[str] | None = None) -> tuple[Path, Path]:
    """(certificate, key) in folder, made now if missing, expired or not naming every address."""
    from cryptography import x509

    wanted = {"localhost", "127.0.0.1", *(addresses if addresses is not None else lan_addresses())}
    cert_path, key_path = folder / CERT_NAME, folder / KEY_NAME
    if cert_path.is_file() and key_path.is_file():
        try:
            cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
            fresh = cert.not_valid_after_utc > datetime.datetime.now(datetime.UTC) + datetime.timedelta(days=1)
            if fresh and wanted <= certificate_names(cert_path):
                return cert_path, key_path
        except (ValueError, x509.ExtensionNotFound):
            pass      # unreadable: make a new one
    _write_certificate(cert_path, key_path, sorted(wanted))
    return cert_path, key_path


def _write_certificate(cert_path: Path, key_path: Path, names: list[str]) -> None:
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    key = ec.generate_private_key(ec.SECP256R1())
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "handteach VR page"),
                         x509.NameAttribute(NameOID.ORGANIZATION_NAME, "handteach")])
    alt: list[x509.GeneralName] = []
    for name in names:
        try:
            alt.append(x509.IPAddress(ipaddress.ip_address(name)))
        except ValueError:
            alt.append(x509.DNSName(name))
    now = datetime.datetime.now(datetime.UTC)
    cert = (x509.CertificateBuilder().subject_name(subject).issuer_name(subject).public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + datetime.timedelta(days=VALID_DAYS))
            .add_extension(x509.SubjectAlternativeName(alt), critical=False)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.ExtendedKeyUsage([x509.oid.ExtendedKeyUsageOID.SERVER_AUTH]), critical=False)
            .sign(key, hashes.SHA256()))
    cert_path.parent.mkdir(parents=True, exist_ok=True)
    key_bytes = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                  serialization.NoEncryption())
    key_path.touch(mode=0o600, exist_ok=True)
    key_path.chmod(0o600)     # the private key is the user's alone
    key_path.write_bytes(key_bytes)
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
