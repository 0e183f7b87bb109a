"""TLS with mutual authentication and access control for the bus across machines (SPEC §4).

    srrl certs DIR [--host gpu.lab]      # a CA and one certificate per kind of process
    srrl router --listen tls/0.0.0.0:7447 --tls DIR          # checks certificates, enforces ACL
    srrl up --side robot --connect tls/gpu.lab:7447 --tls DIR …

`make_certs` writes ca.pem (+ ca.key: keep it off the robot) and <kind>.pem/.key for router,
supervisor, sim, actor and learner, signed by that CA, with subjectAltName localhost, 127.0.0.1
and every --host (the router's name as clients dial it). Every process presents the certificate
of its kind (common name = kind) and accepts only peers signed by the CA: a client without such
a certificate cannot connect. The router's access control (`access_control`) then allows by
default and denies, on ingress: robot commands (`*/*/cmd`) and transitions or success examples
for the learners from anyone but the supervisor, observations (`*/*/obs`) from anyone but the
sim, weights (`*/learner/*/weights`, published or as a query's answer) and the learners'
acknowledgements from anyone but a learner, answers to action and score queries from anyone
but an actor, and heartbeats or liveliness tokens in another kind's name (`*/heartbeat/learner-…`
from a non-learner: a stuck learner cannot be faked alive). It needs every process to be a
client of that router (peers talking directly bypass it).
`openssl` makes the certificates (Debian's package; no Python dependency).
"""

from __future__ import annotations

import subprocess
import tempfile
from pathlib import Path
from typing import Any

KINDS = ("router", "supervisor", "sim", "actor", "learner")
DAYS = 825


def _openssl(*args: str) -> None:
    try:
        subprocess.run(["openssl", *args], check=True, capture_output=True, text=True)
    except FileNotFoundError:
        raise ValueError("openssl is needed to make certificates (apt install openssl)") from None
    except subprocess.CalledProcessError as err:
        raise ValueError(f"openssl {args[0]} failed: {err.stderr.strip()[-300:]}") from None


def make_certs(folder: Path, hosts: list[str] = (), kinds: tuple[str, ...] = KINDS) -> Path:
    """A CA and a certificate per kind in `folder` (created; existing files are replaced)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    ca_key, ca = folder / "ca.key", folder / "ca.pem"
    _openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", str(ca_key),
             "-out", str(ca), "-subj", "/CN=srrl-ca", "-days", str(DAYS))  # fmt: skip
    sans = ["DNS:localhost", "IP:127.0.0.1"]
    for host in hosts:
        sans.append(f"IP:{host}" if host.replace(".", "").isdigit() else f"DNS:{host}")
    with tempfile.TemporaryDirectory() as tmp:
        ext = Path(tmp) / "ext.cnf"
        ext.write_text(
            f"subjectAltName={','.join(sans)}\nbasicConstraints=CA:FALSE\n"
            "keyUsage=digitalSignature,keyEncipherment\n"
            "extendedKeyUsage=serverAuth,clientAuth\n"
        )
        for kind in kinds:
            key, pem = folder / f"{kind}.key", folder / f"{kind}.pem"
            csr = Path(tmp) / f"{kind}.csr"
            _openssl("req", "-newkey", "rsa:2048", "-nodes", "-keyout", str(key), "-out", str(csr),
                     "-subj", f"/CN={kind}")  # fmt: skip
            _openssl("x509", "-req", "-in", str(csr), "-CA", str(ca), "-CAkey", str(ca_key),
                     "-CAcreateserial", "-out", str(pem), "-days", str(DAYS),
                     "-extfile", str(ext))  # fmt: skip
            key.chmod(0o600)
    ca_key.chmod(0o600)
    return folder


def kind_of(service: str) -> str:
    """The certificate a process presents: "learner-forward" → learner, "sim-r0" → sim."""
    kind = service.split("-", 1)[0]
    if kind not in KINDS:
        raise ValueError(f"no certificate kind for process {service!r} (one of {KINDS})")
    return kind


def link_config(folder: Path, kind: str) -> dict[str, Any]:
    """`transport/link/tls` for a process of `kind`: its certificate, the CA, mutual auth."""
    folder = Path(folder)
    files = {"ca": folder / "ca.pem", "cert": folder / f"{kind}.pem", "key": folder / f"{kind}.key"}
    for what, path in files.items():
        if not path.is_file():
            raise ValueError(f"TLS: no {what} file {path} (make them with `srrl certs {folder}`)")
    cert, key = str(files["cert"]), str(files["key"])
    return {
        "root_ca_certificate": str(files["ca"]),
        "enable_mtls": True,
        "listen_private_key": key,
        "listen_certificate": cert,
        "connect_private_key": key,
        "connect_certificate": cert,
    }


# What only one kind of process may send: key expressions, messages, the kind allowed.
_ANSWER = ["reply", "declare_queryable"]
ONLY = {
    "cmd": (["*/*/cmd"], ["put", "delete"], "supervisor"),
    "obs": (["*/*/obs"], ["put", "delete"], "sim"),
    "weights": (["*/learner/*/weights"], ["put", "delete", *_ANSWER], "learner"),
    "feed": (["*/learner/*/transitions", "*/learner/*/examples"], ["put", "delete", "query"],
             "supervisor"),
    "acks": (["*/learner/*/transitions", "*/learner/*/examples"], _ANSWER, "learner"),
    "actions": (["*/*/actor/*/act", "*/*/actor/*/score"], _ANSWER, "actor"),
    "turns": (["*/*/turn"], ["put", "delete"], "supervisor"),
    **{
        f"{kind}-signs": ([f"*/heartbeat/{kind}-$*", f"*/alive/{kind}-$*"],
                          ["put", "delete", "liveliness_token"], kind)
        for kind in ("supervisor", "sim", "actor", "learner")
    },
}  # fmt: skip


def access_control() -> dict[str, Any]:
    """The router's ACL: only the supervisor commands the robot and feeds the learners, only
    the sim reports the robot, only learners publish weights and answer for them, only actors
    answer action and score queries, and each kind alone sends its kind's heartbeats and
    liveliness tokens (subjects: certificate names)."""
    rules = [
        {"id": f"no-{what}", "permission": "deny", "flows": ["ingress"], "messages": messages,
         "key_exprs": keys}
        for what, (keys, messages, _) in ONLY.items()
    ]  # fmt: skip
    policies = [
        {"rules": [f"no-{what}"], "subjects": [f"cn-{k}" for k in KINDS if k not in (ok, "router")]}
        for what, (_, _, ok) in ONLY.items()
    ]
    return {
        "enabled": True,
        "default_permission": "allow",
        "rules": rules,
        "subjects": [{"id": f"cn-{k}", "cert_common_names": [k]} for k in KINDS],
        "policies": policies,
    }
