"""A secured zenoh deployment of one mission: mTLS + user/password + access control.

``python -m rhodec_mav.runtime.secure --mission FILE --out DIR [--endpoint tls/HOST:PORT]``
writes a demo configuration into DIR (needs the ``cryptography`` package, the ``secure``
extra):

* ``ca.pem`` — a private certificate authority (``ca-key.pem`` stays in DIR: move it away);
* ``gcs.pem`` / ``gcs-key.pem`` — the ground station's certificate, common name ``gcs``,
  valid for the endpoint's host; ``agent-<i>.pem`` / ``agent-<i>-key.pem`` — agent i's client
  certificate, common name ``agent-<i>``; ``status.pem`` / ``status-key.pem`` — the operator's
  (``rhodec-gcs status``), common name ``status``;
* ``credentials.txt`` — the user/password dictionary (``agent-<i>:<random password>``,
  ``status:…``);
* ``gcs.json5`` — the ground station as a zenoh **router**: listens only on the TLS endpoint,
  requires client certificates (``enable_mtls``) *and* a user/password from the dictionary,
  and enforces ``access_control`` with ``default_permission: "deny"``;
* ``agent-<i>.json5`` — agent i as a zenoh **client** of that router, with its certificate and
  its user/password; ``status.json5`` — the same for ``rhodec-gcs status``.

The access-control rules (design.md §5): nobody may put on any ``…/agent/*/policy`` key (only
the router's own session — the ground station — publishes policies, and local publications are
not subject to the rules); the subject ``agent-<i>`` (user name *and* certificate common name
must both match) may put only on ``rhodec/<m>/agent/<i>/history`` and ``…/status``, declare its
liveliness token ``rhodec/<m>/alive/<i>``, subscribe to and query only its own ``…/policy``
key, and receive only its own policy. The subject ``status`` (the operator running
``rhodec-gcs status``) is read-only: it may query the ground station's ``…/gcs/status``
queryable and the agents' liveliness tokens (``…/alive/*``) and receive the replies — it may
put nothing, declare nothing and query no policy. A peer without a certificate signed by the
CA or without a valid user/password cannot even open a link; an authenticated agent that tries
another agent's keys is dropped by the router.
"""

from __future__ import annotations

import argparse
import datetime
import ipaddress
import json
import secrets
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rhodec_mav.runtime.messages import Keys

ALL_MESSAGES = ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                "liveliness_token", "declare_liveliness_subscriber", "liveliness_query"]

#: The read-only identity of ``rhodec-gcs status`` (user name and certificate common name).
STATUS_IDENTITY = "status"


@dataclass(frozen=True)
class Identity:
    """One certificate and key pair written to disk."""

    common_name: str
    cert: Path
    key: Path


def _write_key_cert(out: Path, name: str, cn: str, ca: tuple[Any, Any] | None,
                    host: str | None, days: int = 30) -> tuple[Any, Any]:
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    key = ec.generate_private_key(ec.SECP256R1())
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])
    now = datetime.datetime.now(datetime.UTC)
    issuer_key, issuer = (key, subject) if ca is None else (ca[0], ca[1].subject)
    b = (x509.CertificateBuilder().subject_name(subject).issuer_name(issuer)
         .public_key(key.public_key()).serial_number(x509.random_serial_number())
         .not_valid_before(now - datetime.timedelta(minutes=5))
         .not_valid_after(now + datetime.timedelta(days=days)))
    if ca is None:
        b = b.add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
        b = b.add_extension(x509.KeyUsage(
            digital_signature=True, key_cert_sign=True, crl_sign=True, content_commitment=False,
            key_encipherment=False, data_encipherment=False, key_agreement=False,
            encipher_only=False, decipher_only=False), critical=True)
    else:
        b = b.add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        b = b.add_extension(x509.ExtendedKeyUsage(
            [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
        names: list[x509.GeneralName] = [x509.DNSName("localhost"), x509.DNSName(cn)]
        if host:
            try:
                names.append(x509.IPAddress(ipaddress.ip_address(host)))
            except ValueError:
                names.append(x509.DNSName(host))
        names.append(x509.IPAddress(ipaddress.ip_address("127.0.0.1")))
        b = b.add_extension(x509.SubjectAlternativeName(names), critical=False)
    cert = b.sign(issuer_key, hashes.SHA256())
    (out / f"{name}-key.pem").write_bytes(key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption()))
    (out / f"{name}.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    (out / f"{name}-key.pem").chmod(0o600)
    return key, cert


def identities(n_agents: int, extra: Sequence[str] = ()) -> list[str]:
    """Every identity of a demo configuration: ``gcs``, ``agent-1`` …, ``status``, ``extra``."""
    return ["gcs", *[f"agent-{i}" for i in range(1, n_agents + 1)], STATUS_IDENTITY, *extra]


def make_certificates(out: Path, n_agents: int, host: str = "127.0.0.1",
                      extra: Sequence[str] = ()) -> dict[str, Identity]:
    """A CA and one certificate per identity (:func:`identities`)."""
    out.mkdir(parents=True, exist_ok=True)
    ca = _write_key_cert(out, "ca", "rhodec-mav demo CA", None, None)
    ids = {}
    for cn in identities(n_agents, extra):
        _write_key_cert(out, cn, cn, ca, host)
        ids[cn] = Identity(cn, out / f"{cn}.pem", out / f"{cn}-key.pem")
    return ids


def access_control(mission: str, n_agents: int) -> dict[str, Any]:
    """The ground-station router's ``access_control`` section (module docstring)."""
    k = Keys(mission)
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    # The router tells its clients which subscribers and queryables exist (a client publisher
    # drops what nobody subscribes to); declarations carry no data, and the ground station
    # declares wildcards (…/agent/*/history) that no per-agent key includes.
    rules.append({"id": "declarations", "permission": "allow", "flows": ["egress"],
                  "messages": ["declare_subscriber", "declare_queryable",
                               "declare_liveliness_subscriber"],
                  "key_exprs": [f"{k.root}/**"]})
    for i in range(1, n_agents + 1):
        rules += [
            {"id": f"agent-{i}-publish", "permission": "allow", "flows": ["ingress"],
             "messages": ["put"], "key_exprs": [k.history(i), k.status(i)]},
            {"id": f"agent-{i}-own-policy", "permission": "allow", "flows": ["ingress"],
             "messages": ["declare_subscriber", "query"], "key_exprs": [k.policy(i)]},
            {"id": f"agent-{i}-liveliness", "permission": "allow", "flows": ["ingress"],
             "messages": ["liveliness_token"], "key_exprs": [k.alive(i)]},
            {"id": f"agent-{i}-receive", "permission": "allow", "flows": ["egress"],
             "messages": ALL_MESSAGES,
             "key_exprs": [k.policy(i), k.history(i), k.status(i), k.alive(i)]},
        ]
        subjects.append({"id": f"agent-{i}", "usernames": [f"agent-{i}"],
                         "cert_common_names": [f"agent-{i}"]})
        policies.append({"id": f"agent-{i}", "subjects": [f"agent-{i}"],
                         "rules": ["declarations", f"agent-{i}-publish", f"agent-{i}-own-policy",
                                   f"agent-{i}-liveliness", f"agent-{i}-receive"]})
    # rhodec-gcs status: ask the status queryable and the liveliness tokens, read the replies
    st = STATUS_IDENTITY
    rules += [
        {"id": f"{st}-query", "permission": "allow", "flows": ["ingress"],
         "messages": ["query", "liveliness_query"], "key_exprs": [k.gcs_status, k.all_alive]},
        {"id": f"{st}-receive", "permission": "allow", "flows": ["egress"],
         "messages": ["reply", "liveliness_token"], "key_exprs": [k.gcs_status, k.all_alive]},
    ]
    subjects.append({"id": st, "usernames": [st], "cert_common_names": [st]})
    policies.append({"id": st, "subjects": [st],
                     "rules": ["declarations", f"{st}-query", f"{st}-receive"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def gcs_config(mission: str, n_agents: int, endpoint: str, certs: Path,
               dictionary: Path) -> dict[str, Any]:
    """The ground station's zenoh configuration (router, mTLS, user/password, ACL)."""
    return {
        "mode": "router",
        "listen": {"endpoints": [endpoint]},
        "connect": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {"tls": {
                "root_ca_certificate": str(certs / "ca.pem"),
                "listen_certificate": str(certs / "gcs.pem"),
                "listen_private_key": str(certs / "gcs-key.pem"),
                "enable_mtls": True,
            }},
            "auth": {"usrpwd": {"user": "gcs", "password": _password_of(dictionary, "gcs"),
                                "dictionary_file": str(dictionary)}},
        },
        "access_control": access_control(mission, n_agents),
    }


def client_config(endpoint: str, certs: Path, name: str | None, password: str | None
                  ) -> dict[str, Any]:
    """A zenoh client of the ground-station router; ``name`` None: no certificate and no
    user/password (what an outsider has)."""
    tls: dict[str, Any] = {"root_ca_certificate": str(certs / "ca.pem")}
    cfg: dict[str, Any] = {
        "mode": "client",
        "connect": {"endpoints": [endpoint]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"link": {"tls": tls}},
    }
    if name is not None:
        tls |= {"connect_certificate": str(certs / f"{name}.pem"),
                "connect_private_key": str(certs / f"{name}-key.pem"), "enable_mtls": True}
    if name is not None and password is not None:
        cfg["transport"]["auth"] = {"usrpwd": {"user": name, "password": password}}
    return cfg


def _password_of(dictionary: Path, user: str) -> str:
    for line in dictionary.read_text().splitlines():
        u, _, p = line.partition(":")
        if u == user:
            return p
    raise KeyError(user)


def write_demo(mission: str, n_agents: int, out: Path, endpoint: str,
               extra_identities: Sequence[str] = ()) -> dict[str, Path]:
    """Write certificates, dictionary and JSON5 configs (module docstring); returns the
    config paths by identity (``gcs``, ``agent-1`` …, ``status``, the extra ones)."""
    host = endpoint.partition("/")[2].rpartition(":")[0] or "127.0.0.1"
    make_certificates(out, n_agents, host, extra_identities)
    users = identities(n_agents, extra_identities)
    dictionary = out / "credentials.txt"
    dictionary.write_text("".join(f"{u}:{secrets.token_urlsafe(18)}\n" for u in users))
    dictionary.chmod(0o600)
    paths = {"gcs": out / "gcs.json5"}
    paths["gcs"].write_text(json.dumps(
        gcs_config(mission, n_agents, endpoint, out, dictionary), indent=2))
    for u in users[1:]:
        p = out / f"{u}.json5"
        p.write_text(json.dumps(client_config(endpoint, out, u, _password_of(dictionary, u)),
                                indent=2))
        paths[u] = p
    return paths


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m rhodec_mav.runtime.secure",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--mission", required=True, metavar="FILE")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--endpoint", default="tls/127.0.0.1:7447",
                   help="the ground station's TLS endpoint (default tls/127.0.0.1:7447)")
    args = p.parse_args(argv)
    from rhodec_mav.mission import MissionError, load_mission

    try:
        m = load_mission(args.mission)
        paths = write_demo(m.name, m.model.n_agents, Path(args.out), args.endpoint)
    except (MissionError, OSError, ValueError) as exc:
        print(f"secure: error: {exc}", file=sys.stderr)
        return 2
    except ImportError:
        print("secure: error: needs the 'secure' extra (cryptography is not installed): "
              "pip install 'rhodec-mav[secure]'", file=sys.stderr)
        return 2
    for name, path in paths.items():
        print(f"{name}: --zenoh-config {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
