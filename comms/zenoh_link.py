"""Zenoh transport of neighbour states: keys, session configuration, liveliness.

Key layout under one configurable prefix (two swarms with different prefixes never
see each other)::

    {prefix}/state/{id}              all-to-all: every companion subscribes {prefix}/state/*
    {prefix}/cell/{cx}/{cy}/{id}     spatially keyed: a companion publishes in its own
                                     grid cell and subscribes to the 3 x 3 cells around it
    {prefix}/alive/{id}              liveliness token of each companion
    {prefix}/hist/{id}               queryable of each companion: its last few published
                                     states (``?seq=K`` for one of them), so a receiver
                                     that missed a sample fetches it instead of hoping for
                                     a resend

Declaration order (subscribers, queryable, then the liveliness token) makes a seen
token mean "this companion's subscriptions are declared": a lockstep host waits for
every peer's token (:meth:`NeighbourLink.wait_for_peers`) before it reports ready.
Every state goes out with a 16-byte attachment, two wall clocks (``<qq`` ns since the
epoch, ``time.time_ns``): the sender's at publish and when the autopilot telemetry that
completed the state arrived (the same when the caller gives none). Receivers histogram
publish-to-delivery latency from the first and keep the second per (sender, sequence)
(:meth:`NeighbourLink.telemetry_ns`), so the decision that uses a state can measure
telemetry-to-decision latency end to end (meaningful across machines only with
synchronised clocks); an 8-byte attachment (publish time only) is still read. The
48-byte payload is unchanged, so receivers that ignore attachments are unaffected.
``express=True`` makes the publisher express (Zenoh writes each state at once instead of
queueing it for a batch). Measured (benchmarks/bench_sitl.py, 50 aircraft, 2 hosts): with
Zenoh's default congestion control (drop) express states sent in a burst are dropped at
the router, 996 fetches in 20 s against none; so it is off by default.

Cells are ``cell_m`` on a side (at least the sensing range), with integer indices
floor(x / cell_m), floor(y / cell_m); negative indices are written as e.g. ``m3``.
Sessions default to peer mode with multicast scouting off and explicit endpoints
(``tcp/127.0.0.1:PORT`` on one host, any reachable address across hosts). A peer does
not relay between two other peers: a star of peers around one listener delivers only
to the listener. Put a router in the middle (one session with ``mode = "router"``, or
``zenohd``) with the companions as clients or peers, or give every peer a listen
endpoint and the others' endpoints to connect to.

Secured (the default of ``shoal fly --keys``, ``shoal swarm`` and SITL): every session
carries a :class:`TlsIdentity` (the swarm's CA, its own certificate, CN ``launcher`` or
``aircraft-K``), endpoints are ``tls/HOST:PORT``, both ends authenticate (mutual TLS) and
the router filters by certificate name (:mod:`comms.zenoh_acl`). The key names a state
is published under carry the sender's id, which the router ties to its certificate;
receivers drop a payload whose id differs from its key's (``sender_mismatch``).
"""

from __future__ import annotations

import json
import math
import struct
import threading
import time
from collections import deque
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

from comms.neighbour_msg import NeighbourState, from_wire, to_wire
from comms.neighbour_table import NeighbourTable

_WALL = struct.Struct("<q")
_STAMPS = struct.Struct("<qq")  # publish wall ns, telemetry wall ns
_SEQ = struct.Struct("<I")  # comms.neighbour_msg wire layout: the sequence number ...
_SEQ_AT = 8  # ... at this offset
#: per sender, how many (sequence, telemetry time) pairs a link keeps for telemetry_ns()
STAMP_HISTORY = 16
POLL_QUEUE = 16384  # samples a deliver="poll" subscription holds until poll() drains it

#: latency histogram: bin b holds delays in [10^(b/BINS_PER_DECADE - 6), next) s
LAT_BINS_PER_DECADE = 100
LAT_BINS = 8 * LAT_BINS_PER_DECADE  # 1 us .. 100 s


def latency_bin(delay_s: float) -> int:
    if not delay_s > 1e-6:
        return 0
    return min(LAT_BINS - 1, int((math.log10(delay_s) + 6.0) * LAT_BINS_PER_DECADE))


def latency_quantile(hist, q: float) -> float:
    """The ``q`` quantile (0..1) of a latency histogram, in seconds (bin centre, log scale)."""
    total = sum(hist)
    if total == 0:
        return math.nan
    target = q * total
    acc = 0
    for b, c in enumerate(hist):
        acc += c
        if acc >= target and c:
            return 10.0 ** ((b + 0.5) / LAT_BINS_PER_DECADE - 6.0)
    return 10.0 ** ((LAT_BINS - 0.5) / LAT_BINS_PER_DECADE - 6.0)


@dataclass(frozen=True)
class TlsIdentity:
    """One Zenoh identity for mutual TLS: the swarm's CA certificate and this session's
    certificate (its common name is the identity the router's access control sees) and
    private key, PEM files (``shoal keys`` writes them, see :mod:`shoal.keys`)."""

    ca_pem: Path
    cert_pem: Path
    key_pem: Path

    def __post_init__(self) -> None:
        for label, p in (("CA certificate", self.ca_pem), ("certificate", self.cert_pem),
                         ("private key", self.key_pem)):
            if not Path(p).is_file():
                raise ValueError(f"zenoh TLS {label} {str(p)!r} is not a file")

    @classmethod
    def from_store(cls, store, name: str) -> "TlsIdentity":
        """Identity ``name`` ("launcher", "aircraft-K") of a key store (:class:`shoal.keys.KeyStore`)."""
        return cls(Path(store.zenoh_ca()), Path(store.zenoh_cert(name)), Path(store.zenoh_key(name)))


@dataclass(frozen=True)
class ZenohConfig:
    """How a companion joins the swarm's Zenoh network.

    ``tls``: None is the open lab set-up (tcp, anyone on the network may join and say
    anything). With an identity every endpoint must be ``tls/HOST:PORT``, only the tls
    protocol is enabled (``transport/link/protocols``), the session presents its
    certificate and checks the other side's against the CA (mutual TLS:
    ``transport/link/tls/enable_mtls``; a connecting session also checks the router's
    name against its certificate, ``verify_name_on_connect``). ``acl_json``: a router's
    ``access_control`` section as JSON text (:func:`comms.zenoh_acl.swarm_acl_json`).
    """

    prefix: str = "shoal/swarm"
    mode: str = "peer"  # "peer" or "client" (through a router)
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    multicast_scouting: bool = False
    lease_ms: int = 2000  # liveliness: a silent session is declared lost after this
    tls: TlsIdentity | None = None
    acl_json: str | None = None

    def __post_init__(self) -> None:
        if self.mode not in ("peer", "client", "router"):
            raise ValueError(f"zenoh mode must be peer, client or router, got {self.mode!r}")
        if not self.prefix or any(c in self.prefix for c in "*$#?") or self.prefix.endswith("/"):
            raise ValueError(f"zenoh prefix {self.prefix!r} must be a plain key expression")
        if self.lease_ms < 100:
            raise ValueError(f"lease_ms must be >= 100, got {self.lease_ms}")
        if self.tls is not None:
            plain = [e for e in (*self.listen, *self.connect) if not e.startswith("tls/")]
            if plain:
                raise ValueError(f"a secured Zenoh session takes tls/HOST:PORT endpoints only, got {plain}")
            if self.multicast_scouting:
                raise ValueError("a secured Zenoh session does not scout (give the router's tls endpoint)")
        if self.acl_json is not None:
            if self.tls is None:
                raise ValueError("access control needs TLS identities (tls=...): without them the router "
                                 "cannot tell who is who")
            json.loads(self.acl_json)

    @property
    def secured(self) -> bool:
        return self.tls is not None

    def with_identity(self, tls: TlsIdentity | None, acl_json: str | None = None) -> "ZenohConfig":
        return replace(self, tls=tls, acl_json=acl_json)

    def to_zenoh(self):
        import zenoh

        c = zenoh.Config()
        c.insert_json5("mode", json.dumps(self.mode))
        c.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        c.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        c.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        c.insert_json5("transport/link/tx/lease", json.dumps(self.lease_ms))
        if self.tls is not None:
            t = self.tls
            # key names: eclipse-zenoh 1.10 DEFAULT_CONFIG.json5, transport/link/tls
            tls = {"root_ca_certificate": str(t.ca_pem), "enable_mtls": True, "verify_name_on_connect": True,
                   "connect_certificate": str(t.cert_pem), "connect_private_key": str(t.key_pem),
                   "close_link_on_expiration": True}
            if self.listen:
                tls.update(listen_certificate=str(t.cert_pem), listen_private_key=str(t.key_pem))
            c.insert_json5("transport/link/tls", json.dumps(tls))
            c.insert_json5("transport/link/protocols", json.dumps(["tls"]))
            c.insert_json5("scouting/gossip/enabled", json.dumps(False))
        if self.acl_json is not None:
            c.insert_json5("access_control", self.acl_json)
        return c


def _idx(k: int) -> str:
    return f"m{-k}" if k < 0 else str(k)


@dataclass(frozen=True)
class Keys:
    prefix: str

    def state(self, aid: int) -> str:
        return f"{self.prefix}/state/{aid}"

    def all_states(self) -> str:
        return f"{self.prefix}/state/*"

    def all_cells(self) -> str:
        return f"{self.prefix}/cell/*/*/*"

    def cell(self, cx: int, cy: int, aid: int) -> str:
        return f"{self.prefix}/cell/{_idx(cx)}/{_idx(cy)}/{aid}"

    def cell_sub(self, cx: int, cy: int) -> str:
        return f"{self.prefix}/cell/{_idx(cx)}/{_idx(cy)}/*"

    def alive(self, aid: int) -> str:
        return f"{self.prefix}/alive/{aid}"

    def all_alive(self) -> str:
        return f"{self.prefix}/alive/*"

    def hist(self, aid: int) -> str:
        return f"{self.prefix}/hist/{aid}"

    @staticmethod
    def id_of(key: str) -> int | None:
        tail = key.rsplit("/", 1)[-1]
        return int(tail) if tail.isascii() and tail.isdigit() else None


def _sample_parts(sample) -> tuple[str, bytes, bytes | None]:
    """What a link reads of a Zenoh sample: its key, payload and attachment (None: none)."""
    att = sample.attachment
    return str(sample.key_expr), sample.payload.to_bytes(), None if att is None else att.to_bytes()


def cell_of(x_m: float, y_m: float, cell_m: float) -> tuple[int, int]:
    """Grid cell of a position (floor(x / cell_m), floor(y / cell_m))."""
    return (math.floor(x_m / cell_m), math.floor(y_m / cell_m))


class SessionHub:
    """One Zenoh session for the links of one process, with one subscription per key.

    A host of several companions (a benchmark; a SITL host could) gives each of its links
    ``session=hub``. A state then crosses the network once per process and reaches Python
    once per process and subscribed key, on one of the hub's subscriptions, which hands it
    to every link that asked for that key (:meth:`NeighbourLink._take`; each link still
    does its own checks and stamps). Without the hub, ten links around one cell each hold
    that cell's subscription, and every state in it wakes ten Zenoh callback threads (zenoh-
    python runs one per subscription), each of which must take the interpreter lock.

    Each declared subscription has its own route (the links it feeds), emptied when the
    last link leaves: samples the old subscription still had queued go nowhere, and a new
    subscription of the same key starts with its own route, so no link gets a sample
    twice. A link that raises on a sample (counted in :attr:`errors`) does not keep it from
    the others. As with a session of its own, a sample already being delivered may still
    reach a link just after it leaves.

    Insecure configurations only (a session holds one TLS identity, and the router's
    access control ties every aircraft's keys to its own). Close the links first, then the
    hub; :meth:`close` undeclares what is left and closes the session.
    """

    def __init__(self, config: ZenohConfig) -> None:
        import zenoh

        if config.secured:
            raise ValueError("a SessionHub holds one identity: under TLS each aircraft's link needs its own "
                             "session")
        self.config = config
        self.session = zenoh.open(config.to_zenoh())
        self._lock = threading.Lock()
        # key -> [links it feeds (a tuple, replaced, never mutated), samples delivered]: one
        # holder per declared subscription, the only one its callback reads and counts in
        self._routes: dict[str, list] = {}
        self._subs: dict[str, object] = {}
        self._retired = 0  # samples counted by routes since emptied
        self.errors = 0  # samples a link raised on

    def subscribe(self, key: str, link: "NeighbourLink") -> "_HubSubscription":
        """Feed ``link`` every sample on ``key`` (declaring the key's subscription if it is the first)."""
        with self._lock:
            if self.session is None:
                raise RuntimeError("the SessionHub is closed")
            route = self._routes.get(key)
            if route is None:
                route = [(link,), 0]  # routed before the declaration: its first samples go somewhere
                try:
                    sub = self.session.declare_subscriber(key, lambda s, r=route: self._deliver(r, s))
                except Exception:
                    route[0] = ()
                    raise
                self._routes[key], self._subs[key] = route, sub
            elif not any(lk is link for lk in route[0]):
                route[0] = route[0] + (link,)
        return _HubSubscription(self, key, link)

    def unsubscribe(self, key: str, link: "NeighbourLink") -> None:
        """``link`` no longer wants ``key``; the last one to leave undeclares the subscription."""
        with self._lock:
            route = self._routes.get(key)
            if route is None:
                return
            links = tuple(lk for lk in route[0] if lk is not link)
            if links:
                route[0] = links
                return
            route[0] = ()  # what the subscription still has queued goes nowhere
            self._retired += route[1]
            del self._routes[key]
            sub = self._subs.pop(key)
        sub.undeclare()

    @property
    def samples(self) -> int:
        """Samples the hub's subscriptions handed to at least one link so far."""
        with self._lock:
            return self._retired + sum(r[1] for r in self._routes.values())

    @property
    def keys(self) -> list[str]:
        """The keys the hub holds a subscription on now."""
        with self._lock:
            return sorted(self._subs)

    def _deliver(self, route: list, sample) -> None:
        links = route[0]
        if not links:
            return
        route[1] += 1  # only this subscription's callback thread writes it
        k, data, raw = _sample_parts(sample)  # once for every link it feeds
        for lk in links:
            try:
                lk._take(k, data, raw)
            except Exception:
                self.errors += 1

    def close(self) -> None:
        with self._lock:
            for route in self._routes.values():
                route[0] = ()
                self._retired += route[1]
            subs, self._subs, self._routes = list(self._subs.values()), {}, {}
            session, self.session = self.session, None
        for sub in subs:
            try:
                sub.undeclare()
            except Exception:
                pass
        if session is not None:
            session.close()

    def __enter__(self) -> "SessionHub":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass(frozen=True)
class _HubSubscription:
    """A link's share of one of the hub's subscriptions (what ``undeclare`` gives back)."""

    hub: SessionHub
    key: str
    link: object

    def undeclare(self) -> None:
        self.hub.unsubscribe(self.key, self.link)


class NeighbourLink:
    """One companion's Zenoh identity: publishes its state, feeds its table.

    Parameters
    ----------
    config : session configuration; aircraft_id : this companion's id;
    table : where received neighbour states go;
    cell_m : None for all-to-all exchange, else the spatial cell size (m);
    clock : receive-time source for the table (simulated clock in lockstep runs).
    history : how many of its own published states the queryable keeps.
    initial_cell : spatially keyed: the cell (from the first position) to subscribe to
        at once, so the subscriptions exist before the token says we are here.
    deliver : ``"callback"`` (default: Zenoh's threads feed the table as samples come)
        or ``"poll"`` (samples wait in Zenoh's queue until :meth:`poll` is called: no
        Python code runs on Zenoh's threads, so a process with many links does not
        fight over the interpreter lock; latency then counts until the poll).
    session : None (default: the link opens its own session from ``config`` and closes it),
        or a :class:`SessionHub` the links of one process share (same prefix; closed by
        whoever opened it once its links are closed). A sample then crosses the network
        once per process, not once per link, and reaches Python once per process and key:
        the hub hands it to each link whose keys select it (each table still gets only
        what its own keys select). Insecure configurations only: under TLS every aircraft
        publishes through a session holding its own certificate.
    """

    def __init__(self, config: ZenohConfig, aircraft_id: int, table: NeighbourTable,
                 cell_m: float | None = None, clock: Callable[[], float] = time.monotonic,
                 on_lost: Callable[[int], None] | None = None, history: int = 8,
                 initial_cell: tuple[int, int] | None = None, deliver: str = "callback",
                 express: bool = False, session=None) -> None:
        import zenoh

        if cell_m is not None and not (cell_m > 0 and math.isfinite(cell_m)):
            raise ValueError(f"cell_m must be a finite length > 0, got {cell_m!r}")
        if deliver not in ("callback", "poll"):
            raise ValueError(f"deliver must be 'callback' or 'poll', got {deliver!r}")
        if session is not None:
            if config.secured:
                raise ValueError("a shared Zenoh session holds one identity: under TLS each aircraft's link "
                                 "needs its own session (session=None)")
            if not isinstance(session, SessionHub):
                raise TypeError(f"session must be a SessionHub (or None), got {type(session).__name__}")
            if session.config.prefix != config.prefix:
                raise ValueError(f"the hub's prefix {session.config.prefix!r} is not the link's {config.prefix!r}")
            if deliver != "callback":
                raise ValueError("links on a SessionHub take callback delivery (the hub's subscriptions call them)")
        self._poll = deliver == "poll"
        self._express = bool(express)
        self.config, self.aircraft_id, self.table = config, aircraft_id, table
        self.keys = Keys(config.prefix)
        self.cell_m = cell_m
        self._clock = clock
        self._on_lost = on_lost
        self.received = 0  # samples delivered by the subscriptions (echoes excluded)
        self.fetched = 0  # states received as query replies
        self.fetch_requests = 0
        self.latency_hist = [0] * LAT_BINS  # publish-to-delivery wall-clock delays
        # sender -> ring of (seq, telemetry wall ns) of its last states, slot seq % STAMP_HISTORY
        self._tel_ns: dict[int, list] = {}
        self._sender_of: dict[str, int | None] = {}  # key -> the sender id it names
        self._sent: deque[tuple[int, bytes]] = deque(maxlen=max(1, int(history)))
        self._sent_lock = threading.Lock()
        self._alive_cv = threading.Condition()
        self.alive_ids: set[int] = set()
        self._subs: dict[str, object] = {}
        self._cell: tuple[int, int] | None = None
        self._pub_key: str | None = None
        self._pub = None
        self._token = self._alive_sub = self._queryable = None
        self._hub = session  # None: the link's own session
        self._session = zenoh.open(config.to_zenoh()) if session is None else session.session
        try:
            # every link hears both layouts' publishers, so a swarm whose companions are keyed
            # differently (one all-to-all, one by cells) still has every pair in range exchange:
            # all-to-all takes every state key and every cell; by cells takes the all-to-all
            # publishers' key too (nobody publishes there when every companion is keyed by cells)
            self._subs[self.keys.all_states()] = self._subscribe(self.keys.all_states())
            if cell_m is None:
                self._subs[self.keys.all_cells()] = self._subscribe(self.keys.all_cells())
            elif initial_cell is not None:
                self._move_to(tuple(initial_cell))
            self._queryable = self._session.declare_queryable(self.keys.hist(aircraft_id), self._on_query)
            self._alive_sub = self._session.liveliness().declare_subscriber(
                self.keys.all_alive(), self._on_alive, history=True)
            # last: a peer that sees this token knows our subscriptions are declared
            self._token = self._session.liveliness().declare_token(self.keys.alive(aircraft_id))
        except Exception:
            if self._hub is None:
                self._session.close()
            else:  # a shared session lives on: take back what this link declared on it
                self._undeclare_all()
            self._session = None
            raise

    # -- receive ---------------------------------------------------------------
    def _subscribe(self, key: str):
        if self._poll:
            import zenoh

            # a FIFO queue, drained by poll(); it holds far more than one lockstep tick
            return self._session.declare_subscriber(key, zenoh.handlers.FifoChannel(POLL_QUEUE))
        if self._hub is not None:
            return self._hub.subscribe(key, self)
        return self._session.declare_subscriber(key, self._on_sample)

    def poll(self) -> int:
        """``deliver="poll"``: feed the table every sample waiting; returns how many."""
        got = 0
        for sub in list(self._subs.values()):
            while (sample := sub.try_recv()) is not None:
                self._on_sample(sample)
                got += 1
        return got

    def _on_sample(self, sample) -> None:
        self._take(*_sample_parts(sample))

    def _take(self, key: str, data: bytes, raw: bytes | None) -> None:
        """One sample: its key, payload and attachment (None: none)."""
        sender = self._sender_of.get(key, -2)
        if sender == -2:  # a key not seen yet (a bounded set: one per sender and cell)
            sender = Keys.id_of(key)
            if len(self._sender_of) < 65536:
                self._sender_of[key] = sender
        if sender == self.aircraft_id:
            return  # our own publication echoed back
        self.received += 1
        if raw is not None:
            if len(raw) == _STAMPS.size:
                pub_ns, tel_ns = _STAMPS.unpack(raw)
                if sender is not None and len(data) >= _SEQ_AT + _SEQ.size:
                    ring = self._tel_ns.get(sender)
                    if ring is None and len(self._tel_ns) < self.table.plausibility.capacity:
                        ring = self._tel_ns[sender] = [None] * STAMP_HISTORY
                    if ring is not None:
                        seq = _SEQ.unpack_from(data, _SEQ_AT)[0]
                        ring[seq % STAMP_HISTORY] = (seq, tel_ns)  # one store: safe against readers
            elif len(raw) == _WALL.size:
                (pub_ns,) = _WALL.unpack(raw)
            else:
                pub_ns = None
            if pub_ns is not None:
                self.latency_hist[latency_bin((time.time_ns() - pub_ns) * 1e-9)] += 1
        # the key names the sender (the router's access control ties it to the sender's
        # certificate): a payload claiming another aircraft is dropped (sender_mismatch)
        self.table.feed(data, self._clock(), sender=sender if sender is not None else -1)

    def telemetry_ns(self, sender: int, seq: int) -> int | None:
        """When the telemetry that completed ``sender``'s state ``seq`` arrived at its
        companion (wall ns, from the state's attachment), if that state came recently."""
        ring = self._tel_ns.get(sender)
        if ring is None:
            return None
        want = seq & 0xFFFFFFFF
        got = ring[want % STAMP_HISTORY]
        return got[1] if got is not None and got[0] == want else None

    def _on_alive(self, sample) -> None:
        aid = Keys.id_of(str(sample.key_expr))
        if aid is None or aid == self.aircraft_id:
            return
        if str(sample.kind).endswith("DELETE"):
            with self._alive_cv:
                self.alive_ids.discard(aid)
            self.table.mark_lost(aid)
            if self._on_lost is not None:
                self._on_lost(aid)
        else:
            with self._alive_cv:
                self.alive_ids.add(aid)
                self._alive_cv.notify_all()

    def wait_for_peers(self, ids, timeout_s: float) -> set[int]:
        """Block until the tokens of every aircraft in ``ids`` are seen (their
        subscriptions are then declared); returns the ones still missing."""
        want = set(ids) - {self.aircraft_id}
        with self._alive_cv:
            self._alive_cv.wait_for(lambda: want <= self.alive_ids, timeout=timeout_s)
            return want - self.alive_ids

    def routers_connected(self) -> int:
        """How many Zenoh routers this session is connected to now (0 when closed)."""
        if self._session is None:
            return 0
        try:
            return len(list(self._session.info.routers_zid()))
        except Exception:
            return 0

    # -- fetch on request --------------------------------------------------------
    def _on_query(self, query) -> None:
        params = str(query.parameters)
        want = None
        for part in params.split(";"):
            k, _, v = part.partition("=")
            if k == "seq" and v.isdigit():
                want = int(v) & 0xFFFFFFFF
        with self._sent_lock:
            held = list(self._sent)
        for seq, data in held:
            if want is None or seq == want:
                query.reply(self.keys.hist(self.aircraft_id), data)

    def fetch(self, aircraft_id: int, seq: int | None = None, timeout_s: float = 5.0) -> None:
        """Ask aircraft ``aircraft_id``'s queryable for its state ``seq`` (all it holds if
        None); replies go into the table as they come (non-blocking)."""
        sel = self.keys.hist(aircraft_id) + ("" if seq is None else f"?seq={int(seq) & 0xFFFFFFFF}")
        self.fetch_requests += 1

        def on_reply(reply) -> None:
            ok = reply.ok
            if ok is None:
                return
            data = ok.payload.to_bytes()
            self.fetched += 1
            # a reply must come on the asked aircraft's own history key, about that aircraft
            if Keys.id_of(str(ok.key_expr)) != aircraft_id:
                self.table.feed(data, self._clock(), sender=-1)
                return
            self.table.feed(data, self._clock(), sender=aircraft_id)

        self._session.get(sel, on_reply, timeout=timeout_s)

    # -- send ------------------------------------------------------------------
    def cell_of(self, x_m: float, y_m: float) -> tuple[int, int]:
        return cell_of(x_m, y_m, self.cell_m)

    def publish(self, state: NeighbourState, telemetry_ns: int | None = None) -> bytes:
        """Publish this aircraft's state (in its current cell when spatially keyed) and
        keep it for the queryable; returns the wire bytes. ``telemetry_ns``: when the
        autopilot telemetry this state comes from arrived (``time.time_ns``; default: now),
        carried in the attachment for end-to-end latency.

        The cell is computed from the position as it goes on the wire (f32), so a
        receiver computing it from the decoded message finds the same cell."""
        if self._hub is not None and self._hub.session is None:
            raise RuntimeError(f"aircraft {self.aircraft_id}'s link: its SessionHub is closed")
        data = to_wire(state)
        with self._sent_lock:
            self._sent.append((state.seq & 0xFFFFFFFF, data))
        if self.cell_m is None:
            key = self.keys.state(self.aircraft_id)
        else:
            wire = from_wire(data)
            cell = self.cell_of(wire.x_m, wire.y_m)
            if cell != self._cell:
                self._move_to(cell)
            key = self.keys.cell(*cell, self.aircraft_id)
        if key != self._pub_key:
            if self._pub is not None:
                self._pub.undeclare()
            self._pub = self._session.declare_publisher(key, express=self._express)
            self._pub_key = key
        now_ns = time.time_ns()
        self._pub.put(data, attachment=_STAMPS.pack(now_ns, now_ns if telemetry_ns is None else int(telemetry_ns)))
        return data

    def _move_to(self, cell: tuple[int, int]) -> None:
        want = {self.keys.cell_sub(cell[0] + dx, cell[1] + dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1)}
        want.add(self.keys.all_states())  # the all-to-all publishers' key stays (see __init__)
        for key in list(self._subs):
            if key not in want:
                sub = self._subs.pop(key)
                if self._poll:  # what it already holds still counts
                    while (sample := sub.try_recv()) is not None:
                        self._on_sample(sample)
                sub.undeclare()
        for key in want - set(self._subs):
            self._subs[key] = self._subscribe(key)
        self._cell = cell

    def _undeclare_all(self) -> None:
        """Undeclare every subscription, publisher, queryable and token of this link, each
        on its own (one that fails does not keep the others declared on a shared session)."""
        for d in (*self._subs.values(), self._pub, self._queryable, self._alive_sub, self._token):
            if d is not None:
                try:
                    d.undeclare()
                except Exception:
                    pass
        self._subs.clear()
        self._pub = self._queryable = self._alive_sub = self._token = None

    def close(self) -> None:
        if self._session is None:
            return
        try:
            self._undeclare_all()
        finally:
            if self._hub is None:
                self._session.close()
            self._session = None

    def __enter__(self) -> "NeighbourLink":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
