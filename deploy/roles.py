"""Roles on the wire: what clients, workers and the aggregator may do on a router.

Each role logs in to its router with its own user name and password (Zenoh's user/password
authentication); the router's access control (Zenoh's ``access_control``, default deny)
admits each role only what docs/PROTOCOL.md gives it:

- ``client``: query ``enslsr/*/plan`` and ``enslsr/*/status`` and get their replies,
  subscribe to ``enslsr/*/result``, look at liveliness under ``enslsr/*/alive/**``.
- ``worker``: declare queryables and reply on ``enslsr/*/member/*/plan|info``, be queried
  there, hold and look up liveliness tokens under ``enslsr/*/alive/member/*``.
- ``aggregator``: declare ``enslsr/*/plan`` and ``enslsr/*/status`` and answer there,
  publish on ``enslsr/*/result``, query the members, follow member liveliness, hold
  ``enslsr/*/alive/aggregator`` and ``enslsr/*/alive/aggregator-claim/*`` and look them
  up (a second aggregator of an ensemble refuses to start, or stops when both started in
  the same instant).
- routers of other hosts (by certificate common name, over mutual TLS): every message on
  ``enslsr/**``; each router polices its own local processes.

Rules are written per direction: ``ingress`` is what a process sends into the router,
``egress`` what the router delivers to it. A key expression a process uses must be
*included* in a rule's key (``enslsr/default/plan`` is in ``enslsr/*/plan``;
``enslsr/**`` is in none of the role keys), so a wildcard declaration cannot widen a role.

:func:`access_control` builds the section the shipped configs carry (``deploy/hosts/*``,
the router of ``enslsr deploy up --secure``); :func:`write_secure` writes a local
deployment's credentials and configs.
"""

from __future__ import annotations

import json
import os
import secrets
from collections.abc import Sequence
from pathlib import Path

ROLES = ("client", "worker", "aggregator")

PLAN, STATUS, RESULT = "enslsr/*/plan", "enslsr/*/status", "enslsr/*/result"
MEMBER_KEYS = ["enslsr/*/member/*/plan", "enslsr/*/member/*/info"]
MEMBER_TOKENS = "enslsr/*/alive/member/*"
AGGREGATOR_TOKEN = "enslsr/*/alive/aggregator"
AGGREGATOR_CLAIMS = "enslsr/*/alive/aggregator-claim/*"
ALIVE = "enslsr/*/alive/**"

ALL_MESSAGES = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
]


def _rule(rid: str, flow: str, messages: list[str], keys: list[str]) -> dict:
    return {
        "id": rid,
        "permission": "allow",
        "flows": [flow],
        "messages": messages,
        "key_exprs": keys,
    }


def role_rules() -> dict[str, list[dict]]:
    """The allow rules of each role (and of the linked routers), by role."""
    return {
        "client": [
            _rule("client-ask", "ingress", ["query"], [PLAN, STATUS]),
            _rule("client-answers", "egress", ["reply", "declare_queryable"], [PLAN, STATUS]),
            _rule("client-watch", "ingress", ["declare_subscriber"], [RESULT]),
            _rule("client-results", "egress", ["put"], [RESULT]),
            _rule(
                "client-liveliness",
                "ingress",
                ["liveliness_query", "declare_liveliness_subscriber"],
                [ALIVE],
            ),
            _rule("client-tokens", "egress", ["liveliness_token"], [ALIVE]),
        ],
        "worker": [
            _rule("worker-serve", "ingress", ["declare_queryable", "reply"], MEMBER_KEYS),
            _rule("worker-queries", "egress", ["query"], MEMBER_KEYS),
            _rule(
                "worker-token", "ingress", ["liveliness_token", "liveliness_query"], [MEMBER_TOKENS]
            ),
            _rule("worker-tokens", "egress", ["liveliness_token"], [MEMBER_TOKENS]),
        ],
        "aggregator": [
            _rule("aggregator-serve", "ingress", ["declare_queryable", "reply"], [PLAN, STATUS]),
            _rule("aggregator-queries", "egress", ["query"], [PLAN, STATUS]),
            _rule("aggregator-publish", "ingress", ["put"], [RESULT]),
            _rule("aggregator-subscribers", "egress", ["declare_subscriber"], [RESULT]),
            _rule("aggregator-ask", "ingress", ["query"], MEMBER_KEYS),
            _rule("aggregator-members", "egress", ["reply", "declare_queryable"], MEMBER_KEYS),
            _rule(
                "aggregator-follow",
                "ingress",
                ["declare_liveliness_subscriber", "liveliness_query"],
                [MEMBER_TOKENS],
            ),
            _rule("aggregator-member-tokens", "egress", ["liveliness_token"], [MEMBER_TOKENS]),
            # its own token and claim, a look for another aggregator's before it starts, and
            # the claims of others that started in the same instant
            _rule(
                "aggregator-token",
                "ingress",
                ["liveliness_token", "liveliness_query", "declare_liveliness_subscriber"],
                [AGGREGATOR_TOKEN, AGGREGATOR_CLAIMS],
            ),
            _rule(
                "aggregator-tokens",
                "egress",
                ["liveliness_token"],
                [AGGREGATOR_TOKEN, AGGREGATOR_CLAIMS],
            ),
        ],
        "routers": [
            {
                "id": "routers",
                "permission": "allow",
                "flows": ["ingress", "egress"],
                "messages": ALL_MESSAGES,
                "key_exprs": ["enslsr/**"],
            }
        ],
    }


def access_control(routers: Sequence[str] = ()) -> dict:
    """The ``access_control`` section of a router: default deny, the three roles by user
    name, and the routers named in ``routers`` by certificate common name."""
    rules = role_rules()
    subjects = [{"id": role, "usernames": [role]} for role in ROLES]
    policies = [{"rules": [r["id"] for r in rules[role]], "subjects": [role]} for role in ROLES]
    kept = [r for role in ROLES for r in rules[role]]
    if routers:
        subjects.append({"id": "routers", "cert_common_names": list(routers)})
        policies.append({"rules": ["routers"], "subjects": ["routers"]})
        kept += rules["routers"]
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": kept,
        "subjects": subjects,
        "policies": policies,
    }


def _write_private(path: Path, text: str) -> None:
    """Create ``path`` readable and writable by its owner only (0600) before writing."""
    path.unlink(missing_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)


def write_secure(folder: str | Path, endpoint: str) -> dict[str, Path]:
    """Fresh random credentials for a local deployment whose router listens on
    ``endpoint``, under ``folder`` (0700; every file 0600): ``users.txt`` (the router's
    user:password dictionary), ``router.json5`` (user and password authentication plus
    the role access control) and one client config per role (``client.json5``,
    ``worker.json5``, ``aggregator.json5``, each connecting to ``endpoint``). Returns the
    paths by name (``users``, ``router`` and the roles)."""
    root = Path(folder)
    root.mkdir(parents=True, exist_ok=True)
    os.chmod(root, 0o700)
    passwords = {role: secrets.token_urlsafe(24) for role in ROLES}
    users = root / "users.txt"
    _write_private(users, "".join(f"{r}:{p}\n" for r, p in passwords.items()))
    router = {
        "mode": "router",
        "listen": {"endpoints": [endpoint]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"dictionary_file": str(users.resolve())}}},
        "access_control": access_control(),
    }
    paths = {"users": users, "router": root / "router.json5"}
    _write_private(paths["router"], json.dumps(router, indent=2) + "\n")
    for role, password in passwords.items():
        cfg = {
            "mode": "client",
            "connect": {"endpoints": [endpoint]},
            "scouting": {"multicast": {"enabled": False}},
            "transport": {"auth": {"usrpwd": {"user": role, "password": password}}},
        }
        paths[role] = root / f"{role}.json5"
        _write_private(paths[role], json.dumps(cfg, indent=2) + "\n")
    return paths
