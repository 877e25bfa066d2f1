"""Per-deployment Zenoh credentials and access control, on by default (``zenoh.auth``).

:func:`make_credentials` draws a fresh password per process identity and, with TLS, a fresh
certificate authority whose key is never written, into ``run_dir/secrets/`` (0700, files
0600); nothing secret is committed.  Identities: ``router``, ``cloud``, ``world``,
``radio-<name>``, ``agent-<i>``, ``observer`` (and ``mocap`` with real vehicles).  The router
enforces :func:`grants`, the cloud's direct link :func:`link_grants` (it knows only the
agents), both default deny.  The grant tables and the ACL document (:func:`access_control`)
are pure.
"""

from __future__ import annotations

import json
import os
import secrets as _secrets
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from deploy.base import wire
from deploy.base.config import DeployConfig, host_port, secured_locator

ROUTER: Final = "router"
CLOUD: Final = "cloud"
WORLD: Final = "world"
OBSERVER: Final = "observer"
MOCAP: Final = "mocap"  # the lab's motion capture, publishing the real vehicles' poses
CLOUD_LINK: Final = "cloud-link"  # the direct link's server certificate: cloud-link.pem
CERT_DAYS: Final = 30  # validity of the generated certificates [days]
CA_NAME: Final = "circumnav deployment CA"


def agent_identity(i: int) -> str:
    return f"agent-{i}"


def radio_identity(name: str) -> str:
    return f"radio-{name}"


def identities(cfg: DeployConfig) -> tuple[str, ...]:
    """Every process identity of the deployment ``cfg``, the router first (``mocap`` only
    with real vehicles located by the lab's motion capture)."""
    radios = tuple(radio_identity(r.name) for r in cfg.radios)
    agents = tuple(agent_identity(i) for i in range(1, cfg.fleet.n + 1))
    lab = (MOCAP,) if cfg.vehicles.real and cfg.vehicles.pose_source == "mocap" else ()
    return (ROUTER, CLOUD, WORLD, *lab, *radios, *agents, OBSERVER)


def secured(cfg: DeployConfig) -> bool:
    """Whether the fleet's processes have identities the router checks: ``zenoh.auth``, or
    ``zenoh.tls`` with ``mutual`` (both default on)."""
    z = cfg.zenoh
    return z.auth.enabled or (z.tls.enabled and z.tls.mutual)


def insecure_warning(cfg: DeployConfig) -> str | None:
    """The line ``circumnav up`` prints when ``cfg`` runs without access control, else None."""
    if secured(cfg):
        return None
    how = "TLS without client identities" if cfg.zenoh.tls.enabled else "no authentication"
    where = " or ".join(e for e in (router_locator(cfg), cfg.cloud_direct) if e)
    return (
        f"warning: security is off (zenoh.auth.enabled = false, {how}): any process that "
        f"reaches {where} can read every key and forge rows, poses and commands "
        "(docs/SECURITY.md)"
    )


def router_locator(cfg: DeployConfig) -> str:
    """The router endpoint: ``zenoh.router``, moved to ``tls/`` when ``zenoh.tls.enabled``."""
    return secured_locator(cfg.zenoh.router, cfg.zenoh.tls.enabled)


# --------------------------------------------------------------------------- pure: the ACL table

# What each action lets a client do, as Zenoh ACL (message, flow) pairs seen at the router;
# "discover" (no data) lets a declared publisher learn its subscribers before it sends.
ACTIONS: Final[Mapping[str, tuple[tuple[str, str], ...]]] = {
    "publish": (("put", "ingress"),),
    "subscribe": (("declare_subscriber", "ingress"), ("put", "egress")),
    "query": (("query", "ingress"), ("reply", "egress")),
    "serve": (("declare_queryable", "ingress"), ("query", "egress"), ("reply", "ingress")),
    "token": (("liveliness_token", "ingress"),),
    "watch": (
        ("declare_liveliness_subscriber", "ingress"),
        ("liveliness_query", "ingress"),
        ("liveliness_token", "egress"),
    ),
    "discover": (("declare_subscriber", "egress"),),
}


@dataclass(frozen=True, slots=True)
class Grant:
    """``identity`` may do ``action`` (a key of :data:`ACTIONS`) on the key expressions
    ``keys`` and on everything they include."""

    identity: str
    action: str
    keys: tuple[str, ...]


def grants(cfg: DeployConfig) -> tuple[Grant, ...]:
    """The access-control table of a deployment (tabled in docs/SECURITY.md: every key has one
    writer, agent i asks only its own bearing and clock, the observer reads everything);
    anything not granted is denied."""
    p, n = cfg.key_prefix, cfg.fleet.n
    ring = wire.ring_key(p)
    out = [*_cloud_grants(p), *_world_grants(cfg), *_radio_grants(cfg)]
    for i in range(1, n + 1):
        out += _agent_grants(cfg, i)
    out += [
        Grant(OBSERVER, "subscribe", (f"{p}/**",)),
        Grant(OBSERVER, "query", (wire.row_key(p, "*"), ring)),
        Grant(OBSERVER, "watch", (f"{p}/alive/**",)),
    ]
    clients = dict.fromkeys(g.identity for g in out)
    readers = [who for who in clients if who not in (CLOUD, OBSERVER)]  # everyone reads the ring
    out += [Grant(who, a, (ring,)) for who in readers for a in ("subscribe", "query")]
    out += [Grant(who, "discover", (f"{p}/**",)) for who in clients]
    return tuple(out)


def _cloud_grants(p: str) -> list[Grant]:
    """The cloud: the access channel's server, the rows' and the ring's only source."""
    ring, metrics = wire.ring_key(p), wire.metrics_key(p, "cloud", "main")
    return [
        Grant(CLOUD, "serve", (wire.row_key(p, "*"), ring)),
        Grant(CLOUD, "subscribe", (wire.request_key(p, "*"),)),
        Grant(CLOUD, "publish", (metrics, wire.reply_key(p, "*"), ring)),
        Grant(CLOUD, "token", (wire.alive_key(p, "cloud", "main"),)),
        Grant(CLOUD, "watch", (wire.alive_key(p, "agent", "*"),)),  # the ring's membership
    ]


def _world_grants(cfg: DeployConfig) -> list[Grant]:
    """The world publishes the emulated vehicles' poses and hears the real ones' (from
    ``mocap``, or their radio); ``mocap`` publishes the real vehicles' lab poses."""
    p = cfg.key_prefix
    real = sorted(v.agent for v in cfg.vehicles.real)
    emulated = [i for i in range(1, cfg.fleet.n + 1) if i not in real]
    out = [
        Grant(WORLD, "publish", (*(wire.pose_key(p, i) for i in emulated), f"{p}/metrics/world/*")),
        Grant(WORLD, "serve", (wire.bearing_key(p, "*"), wire.clock_key(p, "*"))),
        Grant(WORLD, "token", (wire.alive_key(p, "world", "main"),)),
    ]
    if real:
        out.append(Grant(WORLD, "subscribe", tuple(wire.pose_key(p, i) for i in real)))
    if real and cfg.vehicles.pose_source == "mocap":
        out.append(Grant(MOCAP, "publish", tuple(wire.pose_key(p, i) for i in real)))
    return out


def _radio_grants(cfg: DeployConfig) -> list[Grant]:
    """Radio R hears only the commands of the agents it serves and speaks for their vehicles."""
    p, out = cfg.key_prefix, []
    for r in cfg.radios:
        who = radio_identity(r.name)
        pub = [wire.status_key(p, a) for a in r.agents]
        if cfg.vehicles.pose_source == "telemetry":
            pub += [wire.pose_key(p, a) for a in r.agents]
        out += [
            Grant(who, "subscribe", tuple(wire.cmd_key(p, a) for a in r.agents)),
            Grant(who, "publish", (*pub, wire.metrics_key(p, "radio", r.name))),
            Grant(who, "token", (wire.alive_key(p, "radio", r.name),)),
            Grant(who, "watch", tuple(wire.alive_key(p, "agent", str(a)) for a in r.agents)),
        ]
    return out


def _agent_grants(cfg: DeployConfig, i: int) -> list[Grant]:
    """Agent i writes only its own keys and asks only its own bearing and clock."""
    p = cfg.key_prefix
    own = (wire.cmd_key(p, i), wire.telemetry_key(p, i), wire.event_key(p, i))
    hears = (wire.pose_key(p, i), wire.status_key(p, "*"), wire.reply_key(p, i))
    who = agent_identity(i)
    return [
        Grant(who, "publish", (*own, wire.request_key(p, i))),
        Grant(who, "query", (wire.bearing_key(p, i), wire.clock_key(p, i))),
        Grant(who, "subscribe", hears),
        Grant(who, "token", (wire.alive_key(p, "agent", str(i)),)),
        Grant(who, "watch", (wire.alive_key(p, "agent", "*"),)),
    ]


def link_grants(cfg: DeployConfig) -> tuple[Grant, ...]:
    """The access-control table of the cloud's direct link: agent i only publishes its
    requests and hears its replies and the ring (the cloud's session is the link's router)."""
    p = cfg.key_prefix
    out: list[Grant] = []
    for i in range(1, cfg.fleet.n + 1):
        who = agent_identity(i)
        out += [
            Grant(who, "publish", (wire.request_key(p, i),)),
            Grant(who, "subscribe", (wire.reply_key(p, i), wire.ring_key(p))),
            Grant(who, "query", (wire.ring_key(p),)),
            Grant(who, "discover", (f"{p}/**",)),
        ]
    return tuple(out)


def access_control(table: Iterable[Grant], by_username: bool, by_cert_name: bool) -> dict[str, Any]:
    """The router's ``access_control`` document for ``table``, default deny: one subject per
    identity, matched by user name and/or certificate common name (``ValueError`` if neither)."""
    if not (by_username or by_cert_name):
        raise ValueError("access control needs usernames (zenoh.auth) or client certificates")
    merged: dict[tuple[str, str], list[str]] = {}
    for g in table:
        if g.action not in ACTIONS:
            raise ValueError(f"grant {g}: unknown action {g.action!r}")
        merged.setdefault((g.identity, g.action), []).extend(g.keys)
    rules: list[dict[str, Any]] = []
    policy: dict[str, list[str]] = {}
    for (who, action), keys in merged.items():
        for flow in ("ingress", "egress"):
            messages = [m for m, f in ACTIONS[action] if f == flow]
            if not messages:
                continue
            rule_id = f"{who} {action} {flow}"
            rule = {"id": rule_id, "permission": "allow", "flows": [flow], "messages": messages}
            rules.append({**rule, "key_exprs": list(dict.fromkeys(keys))})
            policy.setdefault(who, []).append(rule_id)
    by = {"usernames": by_username, "cert_common_names": by_cert_name}
    subjects = [{"id": who, **{k: [who] for k, on in by.items() if on}} for who in policy]
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": [{"id": who, "rules": ids, "subjects": [who]} for who, ids in policy.items()],
    }


# --------------------------------------------------------------------------- the secrets folder


@dataclass(frozen=True, slots=True)
class Credentials:
    """A deployment's secrets folder and what it enables.  File names are fixed by the
    identity, so a process needs only the folder and its identity."""

    dir: Path
    identities: tuple[str, ...]
    auth: bool
    tls: bool
    mutual: bool

    @property
    def acl(self) -> bool:
        """Whether the router enforces :func:`grants` (clients have identities)."""
        return self.auth or (self.tls and self.mutual)

    @property
    def dictionary_file(self) -> Path:
        """The router's usrpwd dictionary: one ``user:password`` line per client identity."""
        return self.dir / "usrpwd.txt"

    @property
    def link_dictionary_file(self) -> Path:
        """The direct link's usrpwd dictionary: the agents' lines of :attr:`dictionary_file`."""
        return self.dir / "cloud-link-usrpwd.txt"

    @property
    def cloud_link_file(self) -> Path:
        """The direct link's config inserts (JSON), written only when there is one."""
        return self.dir / "cloud-link.json5"

    @property
    def ca_file(self) -> Path:
        return self.dir / "ca.pem"

    @property
    def router_file(self) -> Path:
        """The router's config inserts (JSON), see :func:`load_router_extras`."""
        return self.dir / "router.json5"

    def password_file(self, identity: str) -> Path:
        return self.dir / f"{identity}.password"

    def cert_file(self, identity: str) -> Path:
        return self.dir / f"{identity}.pem"

    def key_file(self, identity: str) -> Path:
        return self.dir / f"{identity}.key"


MANIFEST: Final = "credentials.json"


def _write_secret(path: Path, data: str | bytes) -> None:
    """Write ``data`` to ``path``, readable by the owner only (0600) from the start."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    os.fchmod(fd, 0o600)  # an existing file keeps its mode under O_CREAT
    with os.fdopen(fd, "wb") as fh:
        fh.write(data.encode() if isinstance(data, str) else data)


def make_credentials(cfg: DeployConfig, run_dir: Path) -> Credentials:
    """Fresh credentials for every identity of ``cfg`` in ``run_dir/secrets``: passwords and
    usrpwd dictionaries (auth), the CA and certificates (TLS), the router's and the direct
    link's config inserts, and ``credentials.json`` (no secret).  ``ValueError`` when neither
    auth nor TLS is enabled."""
    z = cfg.zenoh
    if not (z.auth.enabled or z.tls.enabled):
        raise ValueError("make_credentials: neither zenoh.auth nor zenoh.tls is enabled")
    d = run_dir / "secrets"
    d.mkdir(parents=True, exist_ok=True, mode=0o700)
    d.chmod(0o700)
    for old in d.iterdir():  # nothing of an earlier deployment survives
        if old.is_file() or old.is_symlink():
            old.unlink()
    creds = Credentials(d, identities(cfg), z.auth.enabled, z.tls.enabled, z.tls.mutual)
    if creds.auth:
        lines, agents = [], {agent_identity(i) for i in range(1, cfg.fleet.n + 1)}
        for who in creds.identities:
            password = _secrets.token_urlsafe(24)
            _write_secret(creds.password_file(who), password)
            if who != ROUTER:
                lines.append(f"{who}:{password}\n")
        _write_secret(creds.dictionary_file, "".join(lines))
        link_lines = [line for line in lines if line.split(":", 1)[0] in agents]
        _write_secret(creds.link_dictionary_file, "".join(link_lines))
    if creds.tls:
        host = z.router_endpoint[0]
        clients = [w for w in creds.identities if w != ROUTER] if creds.mutual else []
        link_host = host_port(cfg.cloud.listen)[0] if cfg.cloud.listen else None
        for name, data in issue_certificates(host, clients, link_host).items():
            _write_secret(d / name, data)
    flags = {"auth": creds.auth, "tls": creds.tls, "mutual": creds.mutual}
    manifest = {"identities": list(creds.identities), **flags}
    _write_secret(d / MANIFEST, json.dumps(manifest, indent=2))
    _write_secret(creds.router_file, json.dumps(router_config_extras(cfg, creds), indent=1))
    if cfg.cloud_direct:
        _write_secret(creds.cloud_link_file, json.dumps(cloud_link_extras(cfg, creds), indent=1))
    return creds


def load_credentials(secrets_dir: Path) -> Credentials:
    """The :class:`Credentials` that :func:`make_credentials` left in ``secrets_dir``."""
    m = json.loads((secrets_dir / MANIFEST).read_text())
    return Credentials(
        secrets_dir, tuple(m["identities"]), bool(m["auth"]), bool(m["tls"]), bool(m["mutual"])
    )


USRPWD: Final = "transport/auth/usrpwd/"
TLS: Final = "transport/link/tls/"


def _login(creds: Credentials, identity: str) -> dict[str, Any]:
    """The usrpwd user and password of ``identity`` (none without auth)."""
    if not creds.auth:
        return {}
    return {
        USRPWD + "user": identity,
        USRPWD + "password": creds.password_file(identity).read_text(),
    }


def client_extras(creds: Credentials, identity: str) -> dict[str, Any]:
    """Config inserts (json5 path -> value) for a client session of ``identity``."""
    if identity not in creds.identities:
        raise ValueError(f"no credentials for identity {identity!r} in {creds.dir}")
    out = _login(creds, identity)
    if creds.tls:
        out[TLS + "root_ca_certificate"] = str(creds.ca_file)
        if creds.mutual:
            out[TLS + "enable_mtls"] = True
            out[TLS + "connect_certificate"] = str(creds.cert_file(identity))
            out[TLS + "connect_private_key"] = str(creds.key_file(identity))
    return out


def router_config_extras(cfg: DeployConfig, creds: Credentials) -> dict[str, Any]:
    """Config inserts (json5 path -> value) for the router: usrpwd, TLS and access control."""
    table = grants(cfg)
    return _login(creds, ROUTER) | _listener_extras(creds, ROUTER, creds.dictionary_file, table)


def cloud_link_extras(cfg: DeployConfig, creds: Credentials) -> dict[str, Any]:
    """Config inserts for the cloud's direct link: the agents' usrpwd dictionary, TLS and
    :func:`link_grants`."""
    return _listener_extras(creds, CLOUD_LINK, creds.link_dictionary_file, link_grants(cfg))


def _listener_extras(
    creds: Credentials, server: str, dictionary: Path, table: tuple[Grant, ...]
) -> dict[str, Any]:
    """A listener's usrpwd ``dictionary``, TLS (server certificate ``server``) and access
    control (``table``), as far as ``creds`` enables them."""
    out: dict[str, Any] = {USRPWD + "dictionary_file": str(dictionary)} if creds.auth else {}
    if creds.tls:
        out[TLS + "root_ca_certificate"] = str(creds.ca_file)
        out[TLS + "listen_certificate"] = str(creds.cert_file(server))
        out[TLS + "listen_private_key"] = str(creds.key_file(server))
        out[TLS + "enable_mtls"] = creds.mutual
    if creds.acl:
        out["access_control"] = access_control(table, creds.auth, creds.tls and creds.mutual)
    return out


def load_cloud_link_extras(secrets_dir: Path) -> dict[str, Any]:
    """The direct link's inserts written by :func:`make_credentials` (``ValueError`` when
    that deployment had no direct link)."""
    path = load_credentials(secrets_dir).cloud_link_file
    if not path.exists():
        raise ValueError(
            f"{path} is missing: the credentials in {secrets_dir} were made for a deployment "
            'without the cloud\'s direct link (cloud.listen = "")'
        )
    extras: dict[str, Any] = json.loads(path.read_text())
    return extras


def load_router_extras(secrets_dir: Path) -> dict[str, Any]:
    """The router's inserts written by :func:`make_credentials`."""
    extras: dict[str, Any] = json.loads(load_credentials(secrets_dir).router_file.read_text())
    return extras


# --------------------------------------------------------------------------- certificates


def issue_certificates(
    host: str, clients: Iterable[str], link_host: str | None = None
) -> dict[str, bytes]:
    """PEM files (name -> bytes) of a fresh CA (its key dropped), the router's server
    certificate for ``host`` (and localhost), the direct link's for ``link_host``, and a
    client certificate per name in ``clients`` (CN = name); EC P-256, :data:`CERT_DAYS` days."""
    import datetime
    import ipaddress

    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID as EKU
    from cryptography.x509.oid import NameOID

    now = datetime.datetime.now(datetime.UTC)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    unused = ("content_commitment", "key_encipherment", "data_encipherment", "key_agreement")
    off = dict.fromkeys((*unused, "encipher_only", "decipher_only"), False)

    def name(cn: str) -> x509.Name:
        return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])

    def sign(cn: str, key: Any, ca: bool, *extensions: x509.ExtensionType) -> bytes:
        """A certificate for ``cn`` signed by the CA; ``extensions`` non-critical."""
        b = (
            x509.CertificateBuilder()
            .subject_name(name(cn))
            .issuer_name(name(CA_NAME))
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + datetime.timedelta(days=CERT_DAYS))
            .add_extension(x509.BasicConstraints(ca=ca, path_length=0 if ca else None), True)
            .add_extension(
                x509.KeyUsage(digital_signature=True, key_cert_sign=ca, crl_sign=ca, **off), True
            )
        )
        for extension in extensions:
            b = b.add_extension(extension, critical=False)
        return b.sign(ca_key, hashes.SHA256()).public_bytes(serialization.Encoding.PEM)

    def san(h: str) -> x509.GeneralName:
        try:
            return x509.IPAddress(ipaddress.ip_address(h))
        except ValueError:
            return x509.DNSName(h)

    ca_id = x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key())
    out = {"ca.pem": sign(CA_NAME, ca_key, True, ca_id)}

    def leaf(cn: str, server: str | None) -> None:  # server: the host it serves
        key = ec.generate_private_key(ec.SECP256R1())
        usage = EKU.CLIENT_AUTH if server is None else EKU.SERVER_AUTH
        extensions: list[x509.ExtensionType] = [
            x509.ExtendedKeyUsage([usage]),
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()),
        ]
        if server is not None:
            hosts = dict.fromkeys(["localhost", "127.0.0.1", server])
            extensions.append(x509.SubjectAlternativeName([san(h) for h in hosts]))
        out[f"{cn}.pem"] = sign(cn, key, False, *extensions)
        pkcs8, plain = serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
        out[f"{cn}.key"] = key.private_bytes(serialization.Encoding.PEM, pkcs8, plain)

    leaf(ROUTER, server=host)
    if link_host is not None:
        leaf(CLOUD_LINK, server=link_host)
    for cn in clients:
        leaf(cn, server=None)
    return out
