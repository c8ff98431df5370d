"""The Zenoh router's access control for one swarm: who may say what, by certificate.

Every session that reaches the router has passed mutual TLS against the swarm's own CA
(:class:`comms.zenoh_link.TlsIdentity`), so the certificate's common name is a trusted
identity; Zenoh's ``access_control`` matches it (``subjects[].cert_common_names``) and
filters each message the router receives (``ingress``) or forwards (``egress``).
Key names follow the Zenoh 1.x configuration (checked against eclipse-zenoh 1.10.2:
``rules[].messages`` takes ``put``, ``delete``, ``declare_subscriber``, ``query``,
``declare_queryable``, ``reply``, ``liveliness_token``, ``declare_liveliness_subscriber``,
``liveliness_query``; ``flows`` ``ingress`` / ``egress``; ``subjects[]`` ``id``,
``interfaces``, ``cert_common_names``, ``usernames``, ``link_protocols``, ``zids``;
``policies[]`` ``id``, ``rules``, ``subjects``; an explicit deny beats an allow, an allow
beats ``default_permission``).

The policy, default deny, for the keys of :mod:`comms.zenoh_link` and
:mod:`comms.lockstep` under prefix ``P``:

========================  ==================================================================
identity                  may send to the router (ingress)
========================  ==================================================================
``aircraft-K``            put ``P/state/K`` and ``P/cell/*/*/K`` (its own neighbour state
                          only), its liveliness token ``P/alive/K``, its queryable
                          ``P/hist/K`` and replies on it; subscribe ``P/state/*`` and
                          ``P/cell/*/*/*``, watch ``P/alive/*``, query ``P/hist/*``
participant ``NAME``      (the identity a lockstep participant presents, e.g. a SITL
                          host's first aircraft) put ``P/clock/done/NAME`` and
                          ``P/clock/ready/NAME``, token ``P/clock/alive/NAME``; subscribe
                          ``P/clock/tick``
``launcher``              put ``P/clock/tick`` and ``P/launch/**`` (the clock and launch
                          events: nobody else may); subscribe, watch and query ``P/**``
========================  ==================================================================

Every identity of the roster may receive (egress) anything under ``P``: what reaches
the router at all has passed the ingress rules. Anything else, any other identity (a
certificate of the CA with another name), any other prefix: denied.

What this does not stop: an identity misusing what it is allowed (aircraft K lying about
its own position or time, publishing in a wrong cell, flooding its own key) -- the
receiver's plausibility checks (:mod:`comms.neighbour_table`) limit that; a stolen
private key (it is that aircraft); sessions of the router's own process (the launcher's
in-process coordinator is not filtered).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping

LAUNCHER = "launcher"


def aircraft_name(aid: int) -> str:
    return f"aircraft-{int(aid)}"


def _rule(rid: str, messages: list[str], keys: list[str], flow: str = "ingress") -> dict:
    return {"id": rid, "permission": "allow", "flows": [flow], "messages": messages, "key_exprs": keys}


def swarm_acl(prefix: str, aircraft_ids: Iterable[int], participants: Mapping[str, str] | None = None,
              launcher: str = LAUNCHER) -> dict:
    """The ``access_control`` section for the router of one swarm.

    ``aircraft_ids``: the roster; ``participants``: lockstep participant name -> the
    certificate name (identity) that may speak for it; ``launcher``: the identity that
    owns the clock and launch keys.
    """
    if not prefix or prefix.endswith("/") or any(c in prefix for c in "*$#?"):
        raise ValueError(f"zenoh prefix {prefix!r} must be a plain key expression")
    ids = sorted({int(a) for a in aircraft_ids})
    if any(a < 0 for a in ids):
        raise ValueError(f"aircraft ids must be >= 0, got {ids}")
    parts = dict(participants or {})
    for name in parts:
        if not name or any(c in name for c in "/*$#?"):
            raise ValueError(f"participant name {name!r} must be one plain key chunk")
    P = prefix
    rules: list[dict] = []
    subjects: list[dict] = []
    policies: list[dict] = []
    roster = [launcher, *(aircraft_name(a) for a in ids), *parts.values()]
    roster = list(dict.fromkeys(roster))

    def subject(sid: str, names: list[str]) -> str:
        subjects.append({"id": sid, "cert_common_names": names})
        return sid

    # what any roster identity may receive from the router
    rules.append(_rule("egress all", ["put", "delete", "declare_subscriber", "query", "declare_queryable", "reply",
                                      "liveliness_token", "declare_liveliness_subscriber", "liveliness_query"],
                       [f"{P}/**"], flow="egress"))
    policies.append({"rules": ["egress all"], "subjects": [subject("roster", roster)]})
    if ids:
        rules.append(_rule("aircraft read", ["declare_subscriber"], [f"{P}/state/*", f"{P}/cell/*/*/*"]))
        rules.append(_rule("aircraft watch", ["declare_liveliness_subscriber", "liveliness_query"],
                           [f"{P}/alive/*"]))
        rules.append(_rule("aircraft fetch", ["query"], [f"{P}/hist/*"]))
        policies.append({"rules": ["aircraft read", "aircraft watch", "aircraft fetch"],
                         "subjects": [subject("aircraft", [aircraft_name(a) for a in ids])]})
    for a in ids:
        rules.append(_rule(f"own state {a}", ["put"], [f"{P}/state/{a}", f"{P}/cell/*/*/{a}"]))
        rules.append(_rule(f"own token {a}", ["liveliness_token"], [f"{P}/alive/{a}"]))
        rules.append(_rule(f"own history {a}", ["declare_queryable", "reply"], [f"{P}/hist/{a}"]))
        policies.append({"rules": [f"own state {a}", f"own token {a}", f"own history {a}"],
                         "subjects": [subject(f"aircraft {a}", [aircraft_name(a)])]})
    if parts:
        rules.append(_rule("participant clock", ["declare_subscriber"], [f"{P}/clock/tick"]))
        policies.append({"rules": ["participant clock"],
                         "subjects": [subject("participants", sorted(set(parts.values())))]})
    for name, ident in sorted(parts.items()):
        rules.append(_rule(f"participant {name}", ["put"], [f"{P}/clock/done/{name}", f"{P}/clock/ready/{name}"]))
        rules.append(_rule(f"participant token {name}", ["liveliness_token"], [f"{P}/clock/alive/{name}"]))
        policies.append({"rules": [f"participant {name}", f"participant token {name}"],
                         "subjects": [subject(f"participant {name}", [ident])]})
    rules.append(_rule("launcher clock", ["put"], [f"{P}/clock/tick", f"{P}/launch/**"]))
    rules.append(_rule("launcher read", ["declare_subscriber", "declare_liveliness_subscriber", "query",
                                         "liveliness_query"], [f"{P}/**"]))
    policies.append({"rules": ["launcher clock", "launcher read"], "subjects": [subject("launcher", [launcher])]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def swarm_acl_json(prefix: str, aircraft_ids: Iterable[int], participants: Mapping[str, str] | None = None,
                   launcher: str = LAUNCHER) -> str:
    """:func:`swarm_acl` as the JSON text :class:`comms.zenoh_link.ZenohConfig` carries."""
    return json.dumps(swarm_acl(prefix, aircraft_ids, participants, launcher), sort_keys=True)


def secured_router(prefix: str, endpoint: str, store, aircraft_ids: Iterable[int],
                   participants: Mapping[str, str] | None = None, lease_ms: int = 2000):
    """The :class:`comms.zenoh_link.ZenohConfig` of a swarm's router: listening on the TLS
    ``endpoint`` (``tls/HOST:PORT``) with the launcher's identity from key store ``store``
    (:class:`shoal.keys.KeyStore`), mutual TLS, and :func:`swarm_acl` for the roster."""
    from comms.zenoh_link import TlsIdentity, ZenohConfig

    return ZenohConfig(prefix=prefix, mode="router", listen=(endpoint,), lease_ms=lease_ms,
                       tls=TlsIdentity.from_store(store, LAUNCHER),
                       acl_json=swarm_acl_json(prefix, aircraft_ids, participants))
