"""Key expressions of the Zenoh runtime: the one place that builds and parses them.

``ENS`` (ensemble) and ``MEMBER`` ids are single key chunks. Layout::

    enslsr/ENS/plan                      aggregator queryable (client requests)
    enslsr/ENS/status                    aggregator queryable
    enslsr/ENS/result                    aggregator publisher (every selected set)
    enslsr/ENS/alive/aggregator          aggregator liveliness token
    enslsr/ENS/alive/aggregator-claim/Z  token of an aggregator starting or serving (Z: its
                                         Zenoh session id; of two at once, the lower serves)
    enslsr/ENS/member/MEMBER/plan        member queryable (candidate plans)
    enslsr/ENS/member/MEMBER/info        member queryable (its member_info)
    enslsr/ENS/alive/member/MEMBER       member liveliness token
"""

from __future__ import annotations

import re

from enslsr.errors import Code, WireError

ROOT = "enslsr"
NAME_RE = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


def check_name(name: str, what: str = "name") -> str:
    """Ensemble and member names are single key chunks: letters, digits, ``_.-``."""
    if not isinstance(name, str) or not NAME_RE.match(name):
        raise WireError(Code.BAD_MESSAGE, f"{what} {name!r} must match {NAME_RE.pattern}")
    return name


def _ens(ensemble: str) -> str:
    return f"{ROOT}/{check_name(ensemble, 'ensemble')}"


def plan_key(ensemble: str) -> str:
    """The aggregator's queryable: clients send plan requests here."""
    return f"{_ens(ensemble)}/plan"


PLAN_KEY_ANY = f"{ROOT}/*/plan"


def status_key(ensemble: str) -> str:
    """The aggregator's status queryable (live members, counters)."""
    return f"{_ens(ensemble)}/status"


def result_key(ensemble: str) -> str:
    """Where the aggregator publishes every selected plan set."""
    return f"{_ens(ensemble)}/result"


def member_plan_key(ensemble: str, member: str) -> str:
    """One member's queryable for candidate plans."""
    return f"{_ens(ensemble)}/member/{check_name(member, 'member')}/plan"


def member_plan_fanout(ensemble: str) -> str:
    return f"{_ens(ensemble)}/member/*/plan"


def member_info_key(ensemble: str, member: str) -> str:
    """One member's queryable for its member info."""
    return f"{_ens(ensemble)}/member/{check_name(member, 'member')}/info"


def member_token_key(ensemble: str, member: str) -> str:
    """The liveliness token a member holds while it serves."""
    return f"{_ens(ensemble)}/alive/member/{check_name(member, 'member')}"


def member_token_pattern(ensemble: str) -> str:
    return f"{_ens(ensemble)}/alive/member/*"


def aggregator_token_key(ensemble: str) -> str:
    return f"{_ens(ensemble)}/alive/aggregator"


def aggregator_claim_key(ensemble: str, zid: str) -> str:
    """The token an aggregator holds from its start: two that started in the same instant
    both passed the look for ``aggregator_token_key``; the one with the higher session id
    stops when it sees the other's claim."""
    return f"{_ens(ensemble)}/alive/aggregator-claim/{check_name(zid, 'zid')}"


def aggregator_claim_pattern(ensemble: str) -> str:
    return f"{_ens(ensemble)}/alive/aggregator-claim/*"


def key_chunk(key: str, index: int) -> str:
    """Chunk ``index`` of a key expression (``enslsr/ENS/...`` -> index 1 is ENS)."""
    parts = str(key).split("/")
    return parts[index] if len(parts) > index else ""


def ensemble_of(key: str) -> str:
    """The ensemble chunk of any project key (``enslsr/ENS/...``)."""
    return key_chunk(key, 1)


def member_of_token(key: str) -> str:
    """The member id of a liveliness token key (``enslsr/ENS/alive/member/MEMBER``)."""
    return key_chunk(key, 4)


def member_of_reply(key: str, ensemble: str) -> str | None:
    """The member id a reply's key names, or None unless the key is exactly one member's
    plan key of ``ensemble`` with a valid id (a wildcard or a stray key is no member)."""
    parts = str(key).split("/")
    if len(parts) != 5 or parts[:3] != [ROOT, ensemble, "member"] or parts[4] != "plan":
        return None
    return parts[3] if NAME_RE.match(parts[3]) else None
